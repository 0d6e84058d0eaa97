# The defaults (matched to real photographs by scripts/realism_stats.py) without the two
# most turbid coastal types: 7C and 9C give renders far yellower (mean b* 20-40) than any
# of the real photographs measured.
defaults:
  - all
  - _self_
water_types: [I, IA, IB, II, III, 1C, 3C, 5C]
