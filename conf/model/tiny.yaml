# A small network for smoke tests and CPU demos (64 px crops need num_downs <= 6).
defaults:
  - pix2pix
  - _self_
net:
  num_downs: 6
  ngf: 8
discriminator:
  ndf: 8
  n_layers: 2
epochs_constant: 5
epochs_decay: 5
