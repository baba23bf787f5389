# @package _global_
# The realistic synthetic gesture crops the converge preset trains HandClasNet on: 3000 mesh-rendered
# crops at 96 px (250 per preset), palm / back views within 30 degrees.
data:
  synth:
    n: 3000
    image_size: 96
    renderer: mesh
