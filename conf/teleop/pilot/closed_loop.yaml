# Closed-loop perception pilot (handkit.teleop.closed_loop): the scripted stream rendered as RGB-D, then
# perceived and mapped. Move scenarios: hands estimated by 3DHandPoseNet (+ depth for the wrist):
# by default the pose model that ships with handkit (handkit/pretrained/hand_pose3d.onnx; B-VIII circle:
# end-to-end 18.3 mm against the scripted pilot's 7.0); ckpt_path=<run>/checkpoints/last.ckpt for your
# own; ckpt_path=null: an untrained CPU-preset network, flagged "perception: untrained" in the result.
# scenario=gestures: each hand's gesture classified by HandClasNet (pilot.classifier, required).
name: closed_loop
reference_kp: 1.0     # as pilot=scripted: the stream is drawn for this position gain
ckpt_path: ${handkit_pretrained:pose}
detector: null         # a detection checkpoint / ONNX (sides from DuHandLocNet or a two-class head); null: the rendered mask boxes
classifier: null       # scenario=gestures: a HandClasNet checkpoint / ONNX (its classes must name the scenario's gestures)
gesture: "5"
precision: auto        # the networks' execution path (handkit.inference): fp32 | bf16 (weights cast once) | auto
channels_last: true    #   (auto: bf16 where the CPU has AMX / AVX512-BF16); speed and accuracy cost: reports/perf.md
image_size: 128        # rendered frame side, px
depth_window: 5        # median window around the predicted wrist, px
depth_gap_mm: 100.0    # window pixels further than this behind the hand's nearest surface are background
wrist_from: pixel      # pixel: depth at the predicted wrist; surface: the hand's visible surface in its box
noise_mm: 0.0
dropouts: []
swaps: []
