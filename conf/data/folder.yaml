# A folder of RGB + depth pairs (X_rgb.png + X_depth_mm.png, or X.jpg + X_depth.npy).
defaults:
  - embedded
  - _self_
source: folder
source_kwargs:
  path: null             # required: the folder of pairs
  val_fraction: 0.1
