# @package _global_
# Gesture classification within minutes on 2 CPU cores: 64 px crops, batch 32, a few hundred steps
# (the small EfficientNet is in preset_model/cpu_handclasnet.yaml, the data in preset_data/).
data:
  input_size: 64
  batch_size: 32
  num_workers: 0
  cache_images: true
task:
  # NCHW, as the committed CPU-preset reports were trained (channels_last is 7-10 % faster here, but
  # changes the rounding, so those seeds would no longer reproduce their numbers exactly)
  channels_last: false
  optimizer:
    name: adam             # the recipe these presets were measured with (task/gesture.yaml: SGD at paper size)
    lr: 3.0e-3
    milestones: [300]
    interval: step
trainer:
  max_epochs: -1
  max_steps: 400
  val_check_interval: 100
