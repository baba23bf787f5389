# handkit-capture --help (conf/capture.yaml selects it). tests/test_app_help.py checks that it lists
# every group of the app with all its options.
app_name: handkit-capture
header: |
  handkit-capture: frames (images, a video, a webcam, a dataset, a RealSense bag) -> tracked, filtered
  per-hand records (records.jsonl) + an annotated video in runs/capture/<date>_capture_<backend>/.

  Usage: handkit-capture source=PATH|INDEX [key=value ...]
    handkit-capture source=clip.mp4                         # MediaPipe Hands (pretrained)
    handkit-capture source=0 max_frames=300                 # webcam 0
    handkit-capture source=clip.mp4 backend=handkit backends.handkit.detector=det.ckpt backends.handkit.pose=pose.ckpt
footer: |
  handkit-capture --cfg job [overrides] prints the composed config only; --hydra-help: Hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
  paths:  default

  == Settings often changed (key=value) ==
  source=...  backend=mediapipe|handkit  max_frames=N  annotated=FILE|null  fps=F

  == Config ==
  $CONFIG
  ${hydra.help.footer}
