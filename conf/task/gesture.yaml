# Static gesture classification (paper B, SPEC §5, §7 recipe: lr 0.01, x0.1 every 10 of 50 epochs).
_target_: handkit.tasks.gesture.GestureTask
monitor: val/accuracy      # checkpoint selection metric (maximised)
channels_last: true       # train in the NHWC memory layout (handkit.tasks.base.HandTask): faster convolutions (reports/perf.md); the CPU presets keep NCHW
codec: {}                  # no target encoding: the crop is the data step
loss:
  joint: false             # false: cross-entropy per stream (paper B); true: NLL of the fused output
optimizer:
  # Paper B gives lr 0.01 with x0.1 every 10 of 50 epochs but names no optimiser. That recipe is SGD's
  # usual one (Adam's lr is usually 1e-3), so the paper preset uses SGD with momentum 0.9 (a choice, not
  # the paper's word); the CPU presets use Adam at 3e-3 (preset_task/cpu*_gesture.yaml, as measured there).
  name: sgd
  momentum: 0.9
  lr: 1.0e-2
  weight_decay: 0.0
  milestones: [10, 20, 30, 40]
  gamma: 0.1
  interval: epoch
  fused: true               # torch's fused kernel (same update, one kernel per step: 7x faster on CPU for Adam on 3DHandPoseNet)
metric:
  name: top1
  classes: ${data.classes}
