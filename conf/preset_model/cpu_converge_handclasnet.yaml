# @package _global_
# HandClasNet for the converge preset (as preset=cpu): TinyNet-E streams (timm tinynet_e, an EfficientNet-B0 scaled down in
# width, depth and resolution; 0.78 M parameters per stream against B5's 28.4 M).
model:
  backbone: tinynet_e
  drop_rate: 0.1
