# Beyond the paper: a nonuniform medium, a smooth random field (log-std 0.1-0.4) scaling the
# attenuation per pixel, and forward scattering (range-dependent blur), on top of all camera stages.
defaults:
  - all
  - _self_
medium_sigma: [0.1, 0.4]
forward_scatter_px_per_m: [0.0, 0.5]
stages:
  nonuniform_medium: true
  forward_scatter: true
