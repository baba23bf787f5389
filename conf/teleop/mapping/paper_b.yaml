# Paper B's setup: one UR5 arm (the pilot's right hand), gesture -> posture (Table II), lambda = 1.
defaults:
  - default
  - _self_

arms: [right]
mode: semantic
