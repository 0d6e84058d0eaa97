# @package _global_
# The RUIG recipe: NYU Depth v2 (official train split), 10 types x 20 depths, pix2pix
# networks with Adam lr 1e-4, batch 1. Give the data: data.source_kwargs.path=... splits_path=...
defaults:
  - override /data: nyu
  - override /physics: paper_grid
  - override /model: paper
data:
  batch_size: 1
