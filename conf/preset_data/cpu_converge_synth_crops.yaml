# @package _global_
# The realistic synthetic crops the converge preset trains 3DHandPoseNet on: 10000 mesh-rendered
# crops at 128 px (8000 training hands: 10000 steps of batch 32 are 40 epochs of them), palm / back
# views within 60 degrees of tilt and roll (wider than preset=cpu's 40: hands cropped from
# photographs come at any roll). Generating them takes about 4 minutes on one core.
data:
  synth:
    n: 10000
    image_size: 128
    max_tilt_deg: 60
    renderer: mesh
