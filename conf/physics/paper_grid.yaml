# The paper's plain grid: 10 types x 20 discrete depths on unscaled depth, physics only.
defaults:
  - all
  - _self_
discrete_depths_m: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
optical_depth: null
min_t_vertical: null
stages:
  exposure: false
  white_balance: false
  noise: false
  quantize: true
