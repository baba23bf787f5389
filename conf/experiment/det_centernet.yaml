# @package _global_
# CenterNet baseline (paper A Table 1, paper B Tables III-IV).
defaults:
  - override /data: synth_scenes
  - override /model: centernet
  - override /task: detection
