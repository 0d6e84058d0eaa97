model_checkpoint:
  _target_: ruig.lit.callbacks.CheckpointWithLast   # ModelCheckpoint, last.ckpt always the latest state
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch{epoch:04d}-step{step:08d}"
  auto_insert_metric_name: false
  monitor: val/psnr
  mode: max
  save_top_k: 1
  save_last: true
  every_n_train_steps: null
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
sample_ledger:
  _target_: ruig.lit.callbacks.SampleLedger
  path: ${paths.output_dir}/ledger
