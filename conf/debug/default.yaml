# @package _global_
# Quick debugging: one epoch, few batches, no workers, anomaly detection.
trainer:
  max_epochs: 1
  limit_train_batches: 2
  limit_val_batches: 1
  detect_anomaly: true
data:
  num_workers: 0
