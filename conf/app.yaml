# ruig-app [ckpt_path=CKPT or weights.safetensors] [port=7860]: a local page to try the restorer
# The settings, their defaults and what they mean: ruig.cli.webapp.AppConfig (the one place
# they are written); `ruig-app --cfg job` prints them. This file sets only Hydra's own behaviour.
defaults:
  - app_schema
  - _self_
  - override hydra/job_logging: stdout   # no log file left in the working folder

hydra:                   # Hydra writes nothing of its own (no .hydra/, no log file)
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
