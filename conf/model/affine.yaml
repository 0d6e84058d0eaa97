# The compact restorer (ruig.nn.AffineRestorer): smooth per-pixel colour transforms predicted
# at a low working resolution, trained with L1 + SSIM and no discriminator.
_target_: ruig.lit.module.RestorerModule
_recursive_: false
net:
  _target_: ruig.nn.AffineRestorer
  width: 32          # channels of the first level (x1, x2, x4, x8)
  work_size: 128     # short side of the network's working copy of the image
  cross_limit: null  # bound on the cross terms that mix the channels; 0: diagonal transforms
  smooth: 0.0        # Gaussian blur (std in grid cells) of the transforms before they are applied
  mixing: local      # local: a free 3x4 per cell; global: per-cell gain/offset, then one 3x4 per image;
                     # physics: per-cell range and exposure in the image's water model, then one 3x4
  prebalance: 0.0    # 0-1: transforms of the photograph gray-world balanced at this strength (composed in)
discriminator: null  # a PatchDiscriminator here (and losses.gan) adds pix2pix's adversarial term
optimizer:
  _target_: torch.optim.Adam
  lr: 0.0005
  betas: [0.9, 0.999]
losses:              # term: weight (ruig.lit.losses)
  l1: 1.0
  ssim: 0.5          # (1 - SSIM) / 2, kornia, 11 px window
  lab: 0.0           # mean |CIELab difference| / 100 (kornia)
  stats: 0.0         # |per-image mean chroma C* and std of L* differences| / 100 (against grey, flat outputs)
  colours: 0.0       # |a*b* differences from the image mean against the target's| / 100 (cast-free; against grey)
  veil: 0.0          # |predicted - rendered open-water colour| (sRGB L1) from the global branch (auxiliary)
epochs_constant: 30  # epochs of data.train_length samples
epochs_decay: 30
grad_clip: 1.0
noiseless_loss: false  # true: the loss scores the transforms applied to the render without noise
sample_grid: 4
