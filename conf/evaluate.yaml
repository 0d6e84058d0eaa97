# ruig-evaluate: synthetic benchmark per water type and real-photograph metrics.
# Example: ruig-evaluate ckpt_path=logs/train/runs/X/checkpoints/last.ckpt real.input=../shared/data/real_underwater
# The settings, their defaults and what they mean: ruig.cli.evaluate.EvaluateConfig (the one
# place they are written); `ruig-evaluate --cfg job` prints them. This file sets only Hydra's
# own behaviour.
defaults:
  - evaluate_schema
  - _self_
  - override hydra/job_logging: stdout   # no evaluate.log left in the working folder

hydra:
  run:
    dir: .
  output_subdir: null
