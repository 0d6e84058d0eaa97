# @package _global_
# make demo: a small restorer of the kind that ships (ruig.nn.AffineRestorer with physics
# mixing on the half-balanced photograph, L1 + SSIM + the cast-free colour term, renders of
# physics=lamps), trained on the embedded scenes for a few minutes on 2 CPU cores. The
# shipped one (experiment=restorer) is the same network, wider, on real scenes.
defaults:
  - override /model: affine
  - override /physics: lamps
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
  batch_size: 8
  num_workers: 1
  train_length: 320    # samples per epoch (40 batches)
model:
  net:
    width: 16
    mixing: physics
    prebalance: 0.5
  losses:
    colours: 0.15
  epochs_constant: 4
  epochs_decay: 3
train_steps: 240
trainer:
  max_epochs: 1000
  log_every_n_steps: 10
  check_val_every_n_epoch: 2
