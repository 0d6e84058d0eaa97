# @package _global_
# The shipped compact restorer (ruig/weights/MODEL_CARD.md): 700 batches of 16, about 16
# minutes on 2 CPU cores.
#   ruig-train experiment=restorer
# Scenes: in-air photographs, 670 clean underwater photographs (data=mix) and RGB-D frames.
# Targets keep the scenes' colours: each clean crop takes the gray-world gains of its whole
# frame (data.grey_balance_scope=frame), so a crop of red coral on a reef stays red, where a
# balance of the crop alone (an earlier recipe) turned it grey. The targets' lightness is
# then stretched three quarters of the way to the frame's 1st/99th percentiles
# (data.stretch=0.75; chroma and hue kept), so the restorer learns to lift the haze to the
# full range as restored photographs have it. On the LSUI pairs (two seeds) a stretch of 0.5
# took SSIM from 0.854/0.860 to 0.869/0.870 and contrast_vs_reference from 0.77/0.75 to
# 0.89/0.81; with the network below, 0.75 took contrast from 0.86/0.89 to 0.93/0.93.
# The network is the revised model's inverse (model.net.mixing=physics): the global branch
# predicts the photograph's water and one 3x4 colour transform, each cell only a range and
# a grey exposure. It looks at the photograph gray-world balanced at half strength
# (model.net.prebalance=0.5, composed into its transforms). On the LSUI pairs, against the
# free 3x4 per cell (two seeds each): 20.99/20.69 dB against 20.16/20.00, CIEDE2000
# 11.54/11.40 against 12.54/12.46, all 9 leave-one-scene-out splits won in both.
# The weights are averaged over training (EMA, decay 0.99: about the last 100 batches), and
# the checkpoint holds the average: the two seeds then land on nearly the same model.
# The network is 1.5x as wide as model=affine's default (width 48: 4.6 M parameters): on the
# LSUI pairs it won all 9 leave-one-scene-out splits, in PSNR and in CIEDE2000, against width 32.
# The loss adds the cast-free colour term (model.losses.colours=0.15: each pixel's a*, b*
# against its image's mean, so drawing every colour towards grey costs), and 30 % of the
# renders are lit also by a lamp at the camera (physics=lamps, as an ROV's or a diver's
# video light). On the LSUI pairs (two seeds) chroma_vs_reference went from 0.91/0.87 to
# 0.90/0.94, PSNR from 20.99/20.69 to 21.22/21.07 dB and CIEDE2000 from 11.54/11.40 to
# 11.17/11.58; per scene CIEDE2000 rose from 12.14/12.27 to 12.35/12.51 (all under 13).
# A fifth of the renders are mild water (physics.mild_prob=0.2: vertical depth 0.5-3 m,
# median optical depth 0.02-0.15), so that it also learns to leave alone what needs little.
# On the LSUI pairs (seed 0) 21.24 dB / CIEDE2000 11.15 against 21.22 / 11.17, and on the
# held-out fifth of real_degraded every class's chroma, open water's chroma and the darkest
# channel move towards clean photographs' (docs/experiments.md, "Real colour").
defaults:
  - override /data: mix
  - override /model: affine
  - override /physics: lamps
  - override /trainer: cpu
data:
  grey_balance: [1.0, 1.0]     # full gray-world gains (ruig.data.dataset.Augment) ...
  grey_balance_scope: frame    # ... of the whole frame, applied to the crop
  stretch: 0.75                # lightness auto-levels of the targets (ruig.data.dataset.stretch_lightness)
  load_size: 144
  crop_size: 128
  batch_size: 16
  num_workers: 1
  train_length: 1600     # samples per epoch (100 batches)
train_steps: 700
model:
  net:
    width: 48
    mixing: physics
    prebalance: 0.5
  losses:
    colours: 0.15
  epochs_constant: 4    # then the learning rate falls linearly to 0 over 3 epochs
  epochs_decay: 3
callbacks:
  ema:
    _target_: lightning.pytorch.callbacks.EMAWeightAveraging
    decay: 0.99
physics:
  mild_prob: 0.2               # the share of mild water (ruig.data.sampling.SamplerConfig)
trainer:
  max_epochs: 1000
  log_every_n_steps: 20
  check_val_every_n_epoch: 5
