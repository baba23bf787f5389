# The settings of each capture backend (handkit.capture.backends); the one named by `backend` runs.
mediapipe:            # pretrained MediaPipe Hands (optional extra: make install adds it), offline
  model_complexity: 1      # 0 lite | 1 full landmark model (both ship in the wheel)
  max_num_hands: 2
  min_detection_confidence: 0.5
  min_tracking_confidence: 0.5
  static_image_mode: false # false: track between video frames; true: detect in every frame
  mirrored_input: false    # true for a selfie (mirrored) camera
  box_margin: 0.1          # landmark extent grown by this fraction of its longer side per side
  classifier: null         # HandClasNet gesture checkpoint (.ckpt) or .onnx, as backends.handkit.classifier
handkit:              # the project's networks: the shipped pretrained ones (handkit/pretrained/) or your runs'
  detector: ${handkit_pretrained:detector}  # detection checkpoint (.ckpt) or its handkit-export .onnx
  pose: ${handkit_pretrained:pose}          # 3DHandPoseNet checkpoint (.ckpt) or its handkit-export .onnx
  classifier: null         # HandClasNet gesture checkpoint (.ckpt) or its handkit-export .onnx: each hand gets
                           # gesture + gesture_prob (a depth-stream model needs an RGB-D source)
  score_threshold: 0.3       # F1-best on the shipped detector's val split (0.847; recall 0.82, precision 0.87): reports/detector_threshold.md
  max_hands: 2
  precision: auto          # fp32 | bf16 (weights cast once) | auto: bf16 where the CPU has AMX / AVX512-BF16
  channels_last: true      # NHWC weights and inputs (handkit.inference; speed and accuracy cost: reports/perf.md)
  bone_mm: null            # the pilot's reference-bone length, mm (null: the hand model's)
