# Sampling matched to real photographs (scripts/realism_stats.py against real_underwater/):
# the 8 types whose renders overlap real photographs' chromaticity (7C and 9C give renders
# far yellower than any of them), closer ranges (optical depth 0.05-1.2) and darker exposure.
defaults:
  - all
  - _self_
water_types: [I, IA, IB, II, III, 1C, 3C, 5C]
depth_m: [1.0, 15.0]
optical_depth: [0.05, 1.2]
exposure_target: [0.08, 0.25]
