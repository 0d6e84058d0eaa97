# NYU Depth v2 labeled set. Pass the file: data.source_kwargs.path=/data/nyu_depth_v2_labeled.mat
defaults:
  - embedded
  - _self_
source: nyu
source_kwargs:
  path: null             # required: the .mat file
  splits_path: null      # splits.mat for the official 795/654 split
  depth_field: depths    # depths (hole-filled) | rawDepths
  val_fraction: 0.05
