# Capture pilot: a video / camera / image folder / dataset through the capture chain
# (handkit.capture: backend -> tracking -> filtering -> records) into the mapping, frame by frame.
#   handkit-teleop pilot=capture pilot.source=clip.mp4 pilot.backend=mediapipe
defaults:
  - /capture/settings@_here_
  - _self_

name: capture
source: ???            # video file, webcam index, image folder, dataset folder, .bag
reference_kp: 1.0      # unused by this pilot (its motion is the person's); kept for the run record
noise_mm: 0.0
dropouts: []
swaps: []
