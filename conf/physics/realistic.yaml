# The defaults (matched to real photographs by scripts/realism_stats.py) without the two
# most turbid coastal types: 7C and 9C give renders far yellower (mean b* 20-40) than any
# of the real photographs measured. White-balance errors as wide as real cameras make them:
# with a log-std of 0.35 the renders' per-image a*/b* spread (13.1 / 16.4) matches the real
# photographs' (12.8 / 16.1); the default 0.05 gives 6.8 / 11.4.
defaults:
  - all
  - _self_
water_types: [I, IA, IB, II, III, 1C, 3C, 5C]
wb_log_sigma: 0.35
