# @package _global_
# The detectors shrunk for 2 CPU cores: 128 px input (32x32 output cells; the 128 px scenes are in
# preset_data/cpu_synth_scenes.yaml),
# DLA-34 at a quarter of its channels, 32-channel heads, a few hundred steps.
data:
  input_size: 128
  batch_size: 16
  num_workers: 0
model:
  width: 0.25
  head_channels: 32
task:
  # NCHW, as the committed CPU-preset reports were trained (channels_last is 7-10 % faster here, but
  # changes the rounding, so those seeds would no longer reproduce their numbers exactly)
  channels_last: false
  optimizer:
    lr: 2.0e-3
    milestones: [500]
    interval: step
trainer:
  max_steps: 600
  val_check_interval: 200
