# @package _global_
# 3DHandPoseNet shrunk to learn within minutes on 2 CPU cores: 64x64 crops (16x16 heatmaps),
# 32-channel hourglasses, a few hundred steps, and a smaller, easier synthetic set cached in
# memory (the synthetic data's own CPU sizes are in preset_data/cpu_synth_crops.yaml).
data:
  input_size: 64
  batch_size: 32
  num_workers: 0
  cache_images: true
model:
  channels: 32
  hourglass_depth: 3
  part_channels: 16
  fc_hidden: 128
  dropout: 0.1
  fc_grid: 8  # the 8x8 part maps of a 64 crop, unpooled
task:
  # NCHW, as the committed CPU-preset reports were trained (channels_last is 7-10 % faster here, but
  # changes the rounding, so those seeds would no longer reproduce their numbers exactly)
  channels_last: false
  codec:
    sigma: 1.0
  optimizer:
    lr: 2.0e-3
    milestones: [600]
    interval: step
trainer:
  max_steps: 800
  val_check_interval: 200
