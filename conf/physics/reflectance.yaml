# Beyond the paper: reflectance-aware direct signal (Mallett 2019 basis), all camera stages.
defaults:
  - all
  - _self_
stages:
  reflectance: true
