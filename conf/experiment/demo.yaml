# @package _global_
# make demo: a small restorer trained on the embedded data for a few minutes on 2 CPU cores.
defaults:
  - override /model: tiny
  - override /trainer: cpu
data:
  source_kwargs:
    n_train: 32
    n_val: 4
    n_test: 8
    scene_height: 240
    scene_width: 320
  load_size: 160
  crop_size: 128
  batch_size: 4
  num_workers: 1
model:
  num_downs: 7
  ngf: 16
  ndf: 16
  n_layers_d: 3
  lr: 0.0005
  epochs_constant: 20
  epochs_decay: 20
  lambda_l1: 100.0
train_steps: 320
trainer:
  max_epochs: 1000
  log_every_n_steps: 10
  check_val_every_n_epoch: 10
