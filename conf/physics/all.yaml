# Rendering physics and camera stages. All 10 Jerlov types.
water_types: [I, IA, IB, II, III, 1C, 3C, 5C, 7C, 9C]
# Depth, optical depth and exposure: matched to real photographs (scripts/realism_stats.py).
depth_m: [1.0, 15.0]          # vertical depth range (m), sampled uniformly
discrete_depths_m: null       # or a list: sample only these depths
cameras: [nikon_d90]
k_veil: [1.0, 1.0]
optical_depth: [0.05, 1.2]    # median c(550) * range per sample; null = unscaled depth
min_t_vertical: 0.01          # skip (type, depth) with green t_vertical below; null = keep all
exposure_target: [0.08, 0.25]
wb_log_sigma: 0.05
noise_shot: [0.0, 0.002]
noise_read: [0.0, 0.004]
medium_sigma: [0.0, 0.0]      # nonuniform medium: log-std of a smooth attenuation field (stage below)
forward_scatter_px_per_m: [0.0, 0.0]   # forward scattering: blur (px) per metre of range (stage below)
stages:
  decode_srgb: true
  reflectance: false
  nonuniform_medium: false
  forward_scatter: false
  exposure: true
  white_balance: true
  noise: true
  quantize: true
  classic: false          # the classic constant-coefficient model (beta_D = beta_B), for ablations
