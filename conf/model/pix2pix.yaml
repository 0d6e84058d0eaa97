# pix2pix defaults (Isola et al. 2017): unet_256, 70x70 PatchGAN, lr 2e-4, 100 + 100 epochs.
# Every key is an argument of the model (ruig.lit.module.RestorationGAN).
_target_: ruig.lit.module.RestorationGAN
num_downs: 8
ngf: 64
ndf: 64
n_layers_d: 3
norm: batch         # batch | instance | none
dropout: 0.5
gan_mode: vanilla   # vanilla (BCE with logits) | lsgan
lambda_l1: 100.0
lr: 0.0002
beta1: 0.5
beta2: 0.999
epochs_constant: 100
epochs_decay: 100
grad_clip: null
sample_grid: 4
