# In-air and underwater photographs with depth priors + RGB-D folders (ruig.data.photos, mix_sources).
# The default folders are the third-party sets beside the repository (RUIG_SHARED, default
# ../shared); point them at your own: data.source_kwargs.photo_dirs=[/my/photos].
defaults:
  - embedded
  - _self_
source: mix
source_kwargs:
  photo_dirs:
    - ${oc.env:RUIG_SHARED,../shared}/data/inair_kodak
    - ${oc.env:RUIG_SHARED,../shared}/data/inair_bsds
  underwater_dirs:      # clean photographs taken underwater (natural colours), same depth priors
    - ${oc.env:RUIG_SHARED,../shared}/data/clean_underwater
  open_water: false     # true: their open water (smooth, blue) at the prior's far range (ruig.data.photos.open_water_mask)
  rgbd_dirs:
    - ${oc.env:RUIG_SHARED,../shared}/data/rgbd
    - ${oc.env:RUIG_SHARED,../shared}/data/rgbd_slambook
  rgbd_intrinsics:      # fx, fy, cx, cy by file-name prefix; other frames: NYU's
    slambook_ch5: [518.0, 519.0, 325.5, 253.5]    # slambook2 ch5/rgbd/joinMap.cpp
    slambook_ch12: [481.2, -480.0, 319.5, 239.5]  # ICL-NUIM living room (slambook2 ch12; y-up camera)
  embedded: 0          # procedural scenes added to the mix
  variants: 4          # depth-prior draws per photograph
  max_side: 512        # photographs are downscaled to this long side
  val_every: 10        # every 10th photograph / RGB-D frame is held out for validation
unpaired_dirs:          # real degraded photographs, read only for model.losses.real_colour
  - ${oc.env:RUIG_SHARED,../shared}/data/real_degraded
unpaired_clean_dirs:
  - ${oc.env:RUIG_SHARED,../shared}/data/clean_underwater
