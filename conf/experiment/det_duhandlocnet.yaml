# @package _global_
# DuHandLocNet: detector + body-pose network, FK hand points, biological constraint; one class 'hand', side from the body (paper A Tables 1-2).
defaults:
  - override /data: synth_scenes
  - override /model: duhandlocnet
  - override /task: detection
