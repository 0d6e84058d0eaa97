# ruig-restore input=FILE_OR_DIR output=DIR [ckpt_path=CKPT or weights.safetensors]
# The settings, their defaults and what they mean: ruig.cli.restore.RestoreConfig (the one
# place they are written); `ruig-restore --cfg job input=x output=y` prints them. This file
# sets only Hydra's own behaviour.
defaults:
  - restore_schema
  - _self_
  - override hydra/job_logging: stdout   # no restore.log left in the working folder

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
