# The RUIG paper: pix2pix networks, Adam lr 1e-4.
defaults:
  - pix2pix
  - _self_
optimizer:
  lr: 0.0001
