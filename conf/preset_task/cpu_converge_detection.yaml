# @package _global_
# Detectors that converge on 2 CPU cores in about an hour: 256 px input (64x64 output cells),
# DLA-34 at a quarter of its channels (preset_model sets the body network for DuHandLocNet),
# 64-channel heads, 2500 steps of batch 16 (10 epochs of the 4000 scenes), lr x0.1 for the last 500.
data:
  input_size: 256
  batch_size: 16
  num_workers: 0
model:
  width: 0.25
  head_channels: 64
task:
  channels_last: false
  optimizer:
    lr: 2.0e-3
    milestones: [2000]
    interval: step
trainer:
  max_steps: 2500
  val_check_interval: 500
