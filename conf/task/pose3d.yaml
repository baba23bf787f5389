_target_: handkit.tasks.pose3d.Pose3DTask
monitor: val/auc_20_50     # checkpoint selection metric (maximised)
channels_last: true       # train in the NHWC memory layout (handkit.tasks.base.HandTask): faster convolutions (reports/perf.md); the CPU presets keep NCHW
codec:                     # training targets (handkit.codecs.heatmap)
  sigma: 2.0               # hand-joint heatmap Gaussian, heatmap px (heatmaps are input_size / 4)
loss:
  lambda_hm: 0.1
  lambda_pr: 1.0
  lambda_len: 0.001
  lambda_dir: 0.1
  use_bone_loss: true
optimizer:
  name: adam               # Paper A names no optimiser; Adam at its lr 1e-3 (the usual Adam lr)
  lr: 1.0e-3
  weight_decay: 0.0
  milestones: [30, 60]
  gamma: 0.1
  interval: epoch
  fused: true               # torch's fused Adam kernel (same update, one kernel per step: 7x faster on CPU for 3DHandPoseNet)
metric:                  # the evaluation protocol (handkit.tasks.pose3d.score_pose3d); handkit-eval protocol=... swaps it
  name: handkit_root_scale
  alignment: root_scale   # none | root_scale (GT root + GT scale bone) | root_ratio | procrustes | centroid_scale
  root_joint: ${data.root_joint}
  scale_bone: ${data.scale_bone}
  palm_root: false        # RHD reference: score the wrist / middle-MCP midpoint instead of the wrist
  keypoints: null         # indices scored (null: all 21)
  curve_mm: [0.0, 50.0, 20]
  auc_mm: [[20.0, 50.0, 15], [0.0, 50.0, 20]]
  min_valid_points: 1
  # 2D joints of the last stack's heatmaps (peak + sub-pixel fit), scored in image px (handkit.tasks.pose3d.score_pose2d)
  pck2d_thr: 0.2          # 2D PCK threshold, fraction of the ground-truth box's longer side (MMPose)
  auc2d_norm_px: 30.0     # 2D AUC: thresholds 0 .. norm px (MMPose AUC)
  auc2d_thresholds: 20
