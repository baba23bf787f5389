# Data parallel, one process per device: trainer=ddp [trainer.devices=4] [trainer.num_nodes=2].
# On GPUs: every GPU of the node, SyncBatchNorm and fp16 mixed precision. On a machine without a GPU it
# takes the CPU settings of trainer=ddp_cpu (2 gloo processes, fp32, plain BatchNorm: SyncBatchNorm
# needs GPU modules). The evaluation metrics gather the whole split across ranks (handkit.tasks.gather).
#
# World size: data.batch_size is per process, so one step sees batch_size x devices x num_nodes
# samples and a run takes 1 / world_size as many steps per epoch. Nothing is rescaled for you: to keep
# the single-process recipe, divide data.batch_size by the world size; to keep the per-process batch,
# scale task.optimizer.lr by the world size (the linear rule) and say so with the run. metrics.json
# records reproducibility.world_size.
defaults:
  - default
  - _self_
accelerator: ${handkit_if_gpu:gpu,cpu}
strategy: ddp
devices: ${handkit_if_gpu:-1,2}
num_nodes: 1
sync_batchnorm: ${handkit_if_gpu:true,false}
precision: ${handkit_if_gpu:16-mixed,32-true}
use_distributed_sampler: true
