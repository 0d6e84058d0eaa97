# Ablation (c): RUIG's revised model with every camera stage off (no auto-exposure,
# white-balance error, sensor noise or 8-bit quantisation); sampling as `realistic`.
defaults:
  - realistic
  - _self_
stages:
  exposure: false
  white_balance: false
  noise: false
  quantize: false
