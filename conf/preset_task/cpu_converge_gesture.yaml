# @package _global_
# HandClasNet that converges on 2 CPU cores: the smoke preset's 64 px crops and batch 32, 1500 steps
# (16 epochs of the 2400 training crops), lr x0.1 for the last 300.
data:
  input_size: 64
  batch_size: 32
  num_workers: 0
  cache_images: true
task:
  channels_last: false
  optimizer:
    name: adam             # the recipe these presets were measured with (task/gesture.yaml: SGD at paper size)
    lr: 3.0e-3
    milestones: [1200]
    interval: step
trainer:
  max_epochs: -1
  max_steps: 1500
  val_check_interval: 300
