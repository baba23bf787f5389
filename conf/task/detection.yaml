_target_: handkit.tasks.detection.DetectionTask
monitor: val/hand_ap       # checkpoint selection metric (maximised): side-agnostic AP@[.50:.95]
channels_last: true       # train in the NHWC memory layout (handkit.tasks.base.HandTask): faster convolutions (reports/perf.md); the CPU presets keep NCHW
codec:                     # training targets (handkit.codecs.centernet, handkit.codecs.heatmap)
  radius_rule: original    # CenterNet's Gaussian radius as published | corrected
  min_overlap: 0.7
  body_sigma: 2.0          # body heatmap Gaussian, heatmap px
loss:
  weights:                 # CenterNet's weights (SPEC §2); paper B's unit weights: task.loss.weights.lambda_size=1
    lambda_size: 0.1
    lambda_offset: 1.0
    lambda_corner: 1.0
    lambda_body: 1.0
    lambda_bio: 1.0
  bio_window: 2            # L_b soft-argmax window half-size, cells
optimizer:                 # SPEC §7: batch 32, lr 1.25e-4, 140 epochs, x0.1 at 90 and 120
  name: adam               # CenterNet's own recipe (Adam at 1.25e-4), which paper A follows
  lr: 1.25e-4
  weight_decay: 0.0
  milestones: [90, 120]
  gamma: 0.1
  interval: epoch
  fused: true               # torch's fused Adam kernel (same update, one kernel per step: 7x faster on CPU for 3DHandPoseNet)
metric:
  name: detection_${task.metric.protocol}
  protocol: coco           # coco | oxford (GT hands <= small_hand_area px^2 ignored)
  small_hand_area: 1500.0
  top_k: 100
  figure_score: 0.3        # detections drawn in the run's detections_test.png
