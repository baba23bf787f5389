# HandDetNet (paper B, SPEC §2): CenterNet + a 4-corner heatmap head used in training only.
defaults:
  - centernet
  - _self_
name: handdetnet
