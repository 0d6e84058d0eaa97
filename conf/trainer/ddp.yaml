# Lightning DDP. devices/num_nodes from here; batch size is per device.
# With Hydra multirun use strategy=ddp_spawn (or one device per job), so jobs do not
# duplicate their run folders.
defaults:
  - cpu
  - _self_
accelerator: auto
devices: 2
num_nodes: 1
# Two optimizers stepping alternately leave one network unused in each backward pass.
strategy: ddp_find_unused_parameters_true
sync_batchnorm: false   # true on GPUs (SyncBatchNorm needs CUDA)
use_distributed_sampler: true
