# The compact restorer (ruig.nn.AffineRestorer): smooth per-pixel colour transforms predicted
# at a low working resolution, trained with L1 + SSIM and no discriminator.
defaults:
  - pix2pix
  - _self_
generator: affine
width: 32            # channels of the first level (x1, x2, x4, x8)
work_size: 128       # short side of the network's working copy of the image
lambda_gan: 0.0      # > 0 adds pix2pix's PatchGAN loss with this weight
lambda_l1: 1.0
lambda_ssim: 0.5     # kornia.losses.ssim_loss, 11 px window
lambda_lab: 0.0      # mean |CIELab difference| / 100 (kornia)
lambda_stats: 0.0    # |per-image mean chroma C* and std of L* differences| / 100 (against grey, flat outputs)
lambda_veil: 0.0     # |predicted - rendered open-water colour| (sRGB L1) from the global branch (auxiliary)
lr: 0.0005
beta1: 0.9
beta2: 0.999
epochs_constant: 30  # epochs of data.train_length samples
epochs_decay: 30
grad_clip: 1.0
