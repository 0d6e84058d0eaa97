# @package _global_
# The shipped compact restorer (ruig/weights/MODEL_CARD.md): 700 batches of 16, about 10
# minutes on 2 CPU cores.
#   ruig-train experiment=restorer
# The clean crops are gray-world balanced (data.grey_balance) and the renders carry camera
# white-balance errors as wide as real ones (physics=realistic): on the LSUI pairs that took
# CIEDE2000 from 16.8 (neither) to 13.0 and PSNR from 18.2 to 19.5 dB.
# With the first recipe (not re-measured since), longer was not better on real photographs:
# 3500 batches (48 min) raised the synthetic validation PSNR from 18.3 to 19.1 dB but lowered
# the real-pair PSNR (LSUI, 256 px) from 18.4 to 17.5 dB; the network learned to invert the
# renders more fully than real photographs need (open water turned dark blue).
defaults:
  - override /data: mix
  - override /model: affine
  - override /physics: realistic
  - override /trainer: cpu
data:
  grey_balance: [1.0, 1.0]   # clean crops gray-world balanced before rendering (ruig.data.dataset.Augment)
  load_size: 144
  crop_size: 128
  batch_size: 16
  num_workers: 1
  train_length: 1600     # samples per epoch (100 batches)
train_steps: 700
model:
  epochs_constant: 4    # then the learning rate falls linearly to 0 over 3 epochs
  epochs_decay: 3
trainer:
  max_epochs: 1000
  log_every_n_steps: 20
  check_val_every_n_epoch: 5
