# @package _global_
# HandDetNet: CenterNet + training-only corner head (paper B Tables III-IV).
defaults:
  - override /data: synth_scenes
  - override /model: handdetnet
  - override /task: detection
