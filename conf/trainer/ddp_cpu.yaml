# Data parallel on CPU cores: trainer=ddp_cpu [trainer.devices=N] (N processes over gloo, fp32). For
# tests and multi-core servers; each process gets cores / N threads (Lightning sets OMP_NUM_THREADS).
# Batch and learning rate per world size: see trainer/ddp.yaml.
defaults:
  - default
  - _self_
accelerator: cpu
strategy: ddp
devices: 2
num_nodes: 1
sync_batchnorm: false
precision: 32-true
use_distributed_sampler: true
