# Ablation (b): the classic model of earlier synthetic sets (UWCNN style): one wideband
# coefficient per channel and water type for both terms (beta_D = beta_B, taken at 5 m),
# no camera stages; sampling as `realistic`.
defaults:
  - no_camera
  - _self_
stages:
  classic: true
