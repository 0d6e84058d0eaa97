# @package _global_
# Lightning fast_dev_run: one batch of train and val, no checkpoints or logs.
trainer:
  fast_dev_run: true
data:
  num_workers: 0
