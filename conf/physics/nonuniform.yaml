# Beyond the paper: a nonuniform medium, a smooth random field (log-std 0.1-0.4) scaling the
# attenuation per pixel, on top of all camera stages.
defaults:
  - all
  - _self_
medium_sigma: [0.1, 0.4]
stages:
  nonuniform_medium: true
