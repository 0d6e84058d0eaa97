# submitit's local executor: each sweep job runs as a submitit job on this machine, as on a
# cluster (the same engine as hydra=submitit_slurm; pip install 'ruig[cluster]').
# Use: ruig-train -m hydra=submitit_local experiment=smoke model.losses.l1=10,100
defaults:
  - default
  - override launcher: submitit_local
  - _self_
launcher:
  timeout_min: 60
  cpus_per_task: 1
  tasks_per_node: 1
  nodes: 1
