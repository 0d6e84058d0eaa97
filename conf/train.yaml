# ruig-train: the restoration GAN on rendered underwater data.
# Examples:
#   ruig-train experiment=smoke
#   ruig-train -m experiment=smoke physics=ocean,coastal model.losses.l1=10,100
#   ruig-train experiment=paper data.source_kwargs.path=nyu_depth_v2_labeled.mat data.source_kwargs.splits_path=splits.mat
defaults:
  - _self_
  - data: embedded
  - physics: all
  - model: pix2pix
  - trainer: cpu
  - callbacks: default
  - logger: csv
  - paths: default
  - hydra: default
  - experiment: null
  - debug: null

task_name: train
seed: 0
# Batches to train; Lightning's max_steps is set to twice this (one D and one G step per
# batch count as two optimizer steps). null: train for trainer.max_epochs.
train_steps: null
# Resume: a checkpoint path, or "last" (last.ckpt of this run folder; set hydra.run.dir to
# the interrupted run's folder).
ckpt_path: null
# Metric returned to sweepers (Optuna etc.) and written to metrics.json.
monitor: val/psnr
