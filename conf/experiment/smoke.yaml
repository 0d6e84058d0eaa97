# @package _global_
# CI smoke training: tiny network, 64 px crops, a few steps, CPU, well under a minute.
defaults:
  - override /model: tiny
  - override /trainer: cpu
  - override /callbacks: default
data:
  source_kwargs:
    n_train: 4
    n_val: 2
    n_test: 2
    scene_height: 96
    scene_width: 128
  load_size: null
  crop_size: 64
  batch_size: 2
  num_workers: 0
train_steps: 6
trainer:
  max_epochs: 100
  log_every_n_steps: 1
  limit_val_batches: 1
