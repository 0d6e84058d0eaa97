# @package _global_
# pix2pix defaults on the embedded data with RUIG's realistic sampling.
defaults:
  - override /model: pix2pix
data:
  batch_size: 1
  load_size: 286
  crop_size: 256
