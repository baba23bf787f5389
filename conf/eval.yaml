# handkit-eval ckpt_path=runs/.../checkpoints/last.ckpt [data=...] [split=test]
# Rebuilds the network, task and data from the run's saved config.yaml (in a folder above the
# checkpoint), evaluates one split and writes metrics.json in the output folder.
# handkit-eval backend=mediapipe protocol=freihand data=pose3d_folder data.root=DIR [split=test]
# scores a capture backend (conf/capture/backends.yaml) on the split's full images instead.
defaults:
  - paths: default
  - hydra: default
  - trainer: default     # this evaluation's trainer, not the run's: one process (trainer=cpu | gpu | ddp_cpu ...)
  - data: null           # a data config (e.g. data=synth_crops); default: the run's own data config
  - protocol: as_trained # pose: rhd | rhd_minimal_hand | freihand | do_ed; detection: egohands | oxford; or single keys
  - capture/backends@backends  # per-backend settings, used with backend=...
  - override hydra/help: eval
  - _self_

ckpt_path: ???           # the checkpoint to evaluate (not with backend=...)
experiment_name: ${handkit_eval_name:${oc.select:ckpt_path,null},${oc.select:backend,null}}  # the run folder's name
split: test
seed: 0
show_warnings: false     # true: show the library warnings handkit hides as harmless (handkit.cli.common.KNOWN_WARNINGS)
inference:               # the network's execution path in the test loop (handkit.inference), recorded in metrics.json
  precision: fp32        # fp32 (the scores as trained) | bf16 (weights cast once; fast where the CPU has
                         # AMX / AVX512-BF16) | auto (bf16 there, else fp32); cost of bf16 on trained weights: reports/perf.md
  channels_last: true    # NHWC weights and inputs (same numbers to rounding, faster convolutions)
backend: null            # a capture backend (mediapipe | handkit) to score instead of a checkpoint; needs data=...
backends:
  mediapipe:
    static_image_mode: true  # dataset images are unrelated: detect every image afresh
backend_eval:            # backend=... only (handkit.capture.evaluate)
  iou_gate: 0.1          # a detection may match a ground-truth hand whose box it overlaps by this IoU ...
  wrist_gate: 0.5        # ... or whose annotated wrist is within this fraction of the box's longer side
  pck2d_thr: 0.2         # 2D PCK threshold, fraction of the ground-truth box's longer side (MMPose)
  auc2d_norm_px: 30.0    # 2D AUC: thresholds 0 .. norm px (MMPose AUC)
  auc2d_thresholds: 20
  max_images: null       # score only the split's first N images (a quick look)
