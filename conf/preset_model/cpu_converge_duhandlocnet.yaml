# @package _global_
# DuHandLocNet's body network for the converge preset (as preset=cpu): ResNet-18 at a quarter width, 32 deconv filters.
model:
  body_backbone: resnet18
  body_width: 0.25
  body_channels: 32
