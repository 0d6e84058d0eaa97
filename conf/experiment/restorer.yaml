# @package _global_
# The shipped compact restorer: trained on 2 CPU cores in about an hour.
#   ruig-train experiment=restorer
defaults:
  - override /data: mix
  - override /model: affine
  - override /physics: realistic
  - override /trainer: cpu
data:
  load_size: 144
  crop_size: 128
  batch_size: 16
  num_workers: 1
  train_length: 1600     # samples per epoch (100 batches)
train_steps: 3500
model:
  epochs_constant: 20   # then the learning rate falls linearly to 0 over 15 epochs
  epochs_decay: 15
trainer:
  max_epochs: 1000
  log_every_n_steps: 20
  check_val_every_n_epoch: 5
