# @package _global_
# RGB-D early fusion (paper B Table V): HandDetNet on one input variant; sweep them all with
#   handkit-train -m experiment=det_fusion fusion=rgb,depth,fusion1,fusion2,fusion3
defaults:
  - override /data: synth_scenes
  - override /fusion: rgb
  - override /model: handdetnet
  - override /task: detection
