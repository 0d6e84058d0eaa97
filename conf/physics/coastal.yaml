defaults:
  - all
  - _self_
water_types: [1C, 3C, 5C, 7C, 9C]
