# SLURM cluster launcher (optional dependency: pip install 'ruig[cluster]').
# Use: ruig-train -m hydra=submitit_slurm trainer=ddp trainer.devices=4 ...
defaults:
  - default
  - override launcher: submitit_slurm
  - _self_
launcher:
  timeout_min: 1440
  nodes: ${trainer.num_nodes}
  tasks_per_node: ${trainer.devices}
  gpus_per_node: ${trainer.devices}
  cpus_per_task: 8
  mem_gb: 64
  partition: null
