# ruig-generate: export a precomputed underwater data set (clean once per source, every
# (water type, vertical depth) of the grid, a JSONL manifest). Resumable and multiprocess.
# Example: ruig-generate source=nyu source_path=nyu_depth_v2_labeled.mat splits_path=splits.mat \
#          split=train output_dir=ruig_nyu water_types=all depths_m=[1,2,5,10]
# The settings, their defaults and what they mean: ruig.cli.generate.GenerateConfig (the one place
# they are written); `ruig-generate --cfg job` prints them. This file sets only Hydra's own behaviour.
defaults:
  - generate_schema
  - _self_
  - override hydra/job_logging: stdout   # no log file left in the working folder

hydra:                   # Hydra writes nothing of its own (no .hydra/, no log file): only output_dir
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
