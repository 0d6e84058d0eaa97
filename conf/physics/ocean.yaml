defaults:
  - all
  - _self_
water_types: [I, IA, IB, II, III]
