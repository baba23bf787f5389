# Oxford Hands detection (paper B Table IV; Mittal et al. 2011): ground-truth hands of at most 1500 px²
# are ignored (detections on them count neither as true nor false positives); COCO AP and VOC AP@0.5.
task: detection         # refused for runs of another task
name: oxford_hands
protocol: oxford
small_hand_area: 1500.0
