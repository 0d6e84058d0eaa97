# ruig-generate: export a precomputed underwater data set (clean once per source, every
# (water type, vertical depth) of the grid, a JSONL manifest). Resumable and multiprocess.
# Example: ruig-generate source=nyu source_path=nyu_depth_v2_labeled.mat splits_path=splits.mat \
#          split=train output_dir=ruig_nyu water_types=all depths_m=[1,2,5,10]
defaults:
  - generate_schema
  - override hydra/job_logging: stdout   # no log file left in the working folder
  - _self_

source: embedded          # embedded | nyu | folder
source_path: null         # .mat file (nyu) or folder of pairs (folder)
splits_path: null         # NYU splits.mat (official split)
split: null               # train | test (NYU with splits_path)
limit: 8                  # number of source frames (embedded: procedural count; null = all)
water_types: all          # all | ocean | coastal | one type | list
depths_m: [1.0, 5.0, 10.0]
camera: nikon_d90
k_veil: 1.0
optical_depth: null       # e.g. 1.0 scales each scene's range to this median c(550) r; null = unscaled
camera_stages: false      # auto-exposure, white balance, noise and 8-bit output stages
noise_shot: 0.001         # with camera_stages: shot-noise factor (linear units)
noise_read: 0.002         # with camera_stages: read-noise std (linear units)
render_backend: auto      # auto | kernel | torch (ruig.render.render)
format: png               # png | jpg
seed: 0
num_workers: 2
shard: null               # [k, n]: render only the frames whose index % n == k (job k of n; README, "On a cluster")
output_dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
hydra:                   # Hydra writes nothing of its own (no .hydra/, no log file): only output_dir
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
