# ruig-optics: wideband coefficients of the revised model.
# Example: ruig-optics water_types=[I,III,9C] depth_m=5 range_m=5 plot=true
# The settings, their defaults and what they mean: ruig.cli.optics.OpticsConfig (the one place
# they are written); `ruig-optics --cfg job` prints them. This file sets only Hydra's own behaviour.
defaults:
  - optics_schema
  - _self_
  - override hydra/job_logging: stdout   # no log file left in the working folder

hydra:                   # Hydra writes nothing of its own (no .hydra/, no log file): only output_dir
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
