# pix2pix defaults (Isola et al. 2017): unet_256, 70x70 PatchGAN, Adam lr 2e-4, 100 + 100 epochs.
# The module (ruig.lit.module.RestorerModule) builds the networks and the optimizer from these
# plain settings and stores them in the checkpoint; networks come from the allow-list
# ruig.nn.NETWORKS. Replace a network whole: '~model.net' '+model.net={_target_:...,...}'.
_target_: ruig.lit.module.RestorerModule
_recursive_: false    # net, discriminator and optimizer reach the module as settings
net:
  _target_: ruig.nn.UNetGenerator
  num_downs: 8
  ngf: 64
  norm: batch         # batch | instance | none
  dropout: 0.5
discriminator:        # null: no adversarial term (drop losses.gan too)
  _target_: ruig.nn.PatchDiscriminator
  ndf: 64
  n_layers: 3
  norm: batch
gan_mode: vanilla     # vanilla (BCE with logits) | lsgan
optimizer:            # any torch.optim class; the module adds params=
  _target_: torch.optim.Adam
  lr: 0.0002
  betas: [0.5, 0.999]
losses:               # term: weight (ruig.lit.losses)
  gan: 1.0
  l1: 100.0
epochs_constant: 100
epochs_decay: 100
grad_clip: null
sample_grid: 4
