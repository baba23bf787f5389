# The capture chain's settings, shared by handkit-capture and handkit-teleop pilot=capture.
defaults:
  - /capture/backends@backends
  - _self_

backend: mediapipe     # a key of `backends`
fps: 30.0              # frame rate of image folders and datasets (videos and cameras report their own)
max_frames: null       # stop after this many frames (webcams run until stopped otherwise)
intrinsics: null       # [fx, fy, cx, cy] px when the source has no K
fov_deg: 60.0          # else a pinhole of this horizontal field of view, centred
stills: auto           # auto: a photo or a folder of photos is a set of unrelated stills, each detected afresh
                       # (tracker.min_hits 1, no filter, MediaPipe static mode); true / false: force it on / off
tracker:
  iou_gate: 0.1        # a detection continues a track when their boxes overlap by this IoU
  min_hits: 2          # frames a hand must be seen before its records are written
  max_misses: 5        # frames a track survives unseen (a re-acquired hand needs min_hits again after)
  swap_iou: 0.5        # a detection this close to the other side's track is that hand (side label flipped)
filter:                # One Euro filter on joints and wrist (Casiez et al. 2012); null: none
  min_cutoff_hz: 1.0
  beta: 0.05
  d_cutoff_hz: 1.0
wrist:
  depth_window: 5      # px window of the median depth at the wrist
  depth_gap_mm: 100.0  # depth further than this behind the hand's nearest surface is background
