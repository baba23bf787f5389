# Multi-GPU / multi-node data parallel: trainer=ddp trainer.devices=4 trainer.num_nodes=2
defaults:
  - default
  - _self_
accelerator: gpu
strategy: ddp
devices: -1
num_nodes: 1
sync_batchnorm: true
precision: 16-mixed
use_distributed_sampler: true
