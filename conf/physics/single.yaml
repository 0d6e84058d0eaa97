# One water type; choose it with physics.water_types=[9C]
defaults:
  - all
  - _self_
water_types: [III]
