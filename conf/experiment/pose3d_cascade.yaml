# @package _global_
# 3DHandPoseNet ablation (paper A, Fig. 9): cascade — cascade=true, bone-constraint losses=false.
defaults:
  - override /data: synth_crops
  - override /model: pose3dnet
  - override /task: pose3d

model:
  cascade: true
task:
  loss:
    use_bone_loss: false
