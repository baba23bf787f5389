# DuHandLocNet (paper A, SPEC §2): the detector in parallel with a SimpleBaseline body network;
# the body FK hand points give each hand its side and the biological constraint loss.
defaults:
  - centernet
  - _self_
name: duhandlocnet
body_backbone: resnet50
body_width: 1.0
body_channels: 256
body_weights: null
fk_ratio: 0.3            # P_hand = P_wrist + r (P_wrist - P_elbow); fit r: handkit-data fit-fk-ratio DATASET [--split train] -> model.fk_ratio=<r>
gate_px: 64.0            # handedness gate, input px
body_beta: 100.0         # body soft-argmax sharpness
body_input_size: null    # side of the image the body net sees, a divisor of input_size (null: input_size);
                         # the paper leaves it open: 256 at 512 halves the FLOPs (AP effect: reports/perf.md)
