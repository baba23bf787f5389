# SLURM through submitit (the [launchers] extra): handkit-train -m hydra/launcher=slurm trainer=ddp
#   trainer.devices=4 trainer.num_nodes=2 hydra.launcher.partition=gpu experiment=...,... seed=0,1,2
# Each sweep job is one SLURM job of num_nodes nodes x devices tasks; Lightning reads its ranks from
# SLURM (one task per GPU, so trainer.devices must be a number, not -1). hydra/launcher=submitit_local
# runs the same code path as local processes (tested); a real cluster is not tested here.
defaults:
  - submitit_slurm
  - _self_
nodes: ${trainer.num_nodes}
tasks_per_node: ${trainer.devices}
gpus_per_node: ${trainer.devices}
cpus_per_task: 8
mem_gb: 64
timeout_min: 1440
