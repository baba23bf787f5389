_target_: handkit.tasks.pose3d.Pose3DTask
monitor: val/auc_20_50     # checkpoint selection metric (maximised)
loss:
  lambda_hm: 0.1
  lambda_pr: 1.0
  lambda_len: 0.001
  lambda_dir: 0.1
  use_bone_loss: true
optimizer:
  lr: 1.0e-3
  weight_decay: 0.0
  milestones: [30, 60]
  gamma: 0.1
  interval: epoch
metric:
  alignment: root_scale   # none | root_scale (RHD: GT root + GT scale bone) | root_ratio | procrustes | centroid_scale
  root_joint: ${data.root_joint}
  scale_bone: ${data.scale_bone}
