_target_: lightning.Trainer
default_root_dir: ${paths.output_dir}   # val grids and Lightning's files stay in the run folder, also with logger=none
accelerator: cpu
devices: 1
num_nodes: 1
max_epochs: 200
log_every_n_steps: 10
check_val_every_n_epoch: 1
limit_val_batches: null
num_sanity_val_steps: 0
deterministic: false
