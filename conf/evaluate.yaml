# ruig-evaluate: synthetic benchmark per water type and real-photograph no-reference metrics.
# Example: ruig-evaluate ckpt_path=logs/train/runs/X/checkpoints/last.ckpt real.input=../shared/data/real_underwater
defaults:
  - evaluate_schema
  - _self_
  - override hydra/job_logging: stdout   # no evaluate.log left in the working folder

ckpt_path: null            # the model to evaluate; null = the shipped restorer (as ruig-restore); none = no model, input and baselines only
output_dir: evaluation     # report.md, results.json and figures go here
seed: 0
baselines: [gray_world, clahe, udcp]
synthetic:
  enabled: true
  source: embedded         # embedded (held-out test scenes) | nyu (official test split)
  source_kwargs:
    n_test: 8
    scene_height: 240
    scene_width: 320
  water_types: all
  depths_m: [2.0, 5.0, 10.0]
  crop_size: 224
  optical_depth: 1.0       # median c(550) * range of each scene; null = unscaled depth
real:
  input: null              # folder of real underwater photographs
  eval_size: 256           # metrics and restoration at this square size (bicubic); null = native
  limit: null              # at most this many photographs
  methods: {}              # other methods' outputs, added as +real.methods.NAME=FOLDER; files matched by stem
  canny: octave            # Canny inside CCF's CONI: octave (validated) | matlab (§3.3.a)
  no_reference_metrics: true   # UCIQE, UIQM and CCF too (false: full-reference metrics only)
  scenes: null             # CSV `name,scene`: photographs of one scene, for per-scene spread (benchmarks/lsui_scenes.csv)
  grids: ${output_dir}     # folder for real_pairs_grid.png (null: none)
  grid_files: []           # stems to show; [] = best, median and worst by the model's PSNR gain
  grid_tile: 256           # tile height (pixels) in the grids
hydra:
  run:
    dir: .
  output_subdir: null
