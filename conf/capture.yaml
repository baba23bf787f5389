# handkit-capture: frames (images, video, webcam, dataset, RealSense bag) -> hands -> tracked,
# filtered per-hand records (JSON Lines) + an annotated video, in the run folder.
#   handkit-capture source=clip.mp4                                  # MediaPipe backend
#   handkit-capture source=0 max_frames=300                          # webcam 0
#   handkit-capture source=clip.mp4 backend=handkit backends.handkit.detector=det.ckpt backends.handkit.pose=pose.ckpt
defaults:
  - capture/settings@_here_
  - paths: default
  - hydra: default
  - override hydra/help: capture
  - _self_

experiment_name: capture_${backend}
source: ???            # image file / folder, video file, webcam index, dataset folder, .bag
records: records.jsonl     # in the run folder
annotated: auto        # auto: annotated.mp4 for a sequence, annotated/ for stills (one PNG per image, named after
                       # it, at its own size); or a .mp4 / .avi video, a folder name for PNG frames; null: none
