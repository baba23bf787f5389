# @package _global_
# The realistic synthetic scenes the converge preset trains detectors on: 4000 mesh-rendered scenes
# at 256 px (upper bodies with two hands; 40 % zoomed in on one hand, so hands span ~15-250 px).
data:
  synth:
    n: 4000
    image_size: 256
    renderer: mesh
