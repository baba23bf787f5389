# handkit-eval --help (conf/eval.yaml selects it). tests/test_app_help.py checks that it lists
# every group of the app with all its options.
app_name: handkit-eval
header: |
  handkit-eval: score a training checkpoint (or a capture backend) on one split of a dataset and
  write runs/eval/<date>_<run>_<checkpoint>/metrics.json, the whole protocol recorded in it.

  Usage: handkit-eval ckpt_path=FILE [group=option ...] [key=value ...]
    handkit-eval ckpt_path=runs/train/<run>/checkpoints/last.ckpt          # the run's own data, test split
    handkit-eval ckpt_path=... split=val protocol.alignment=procrustes
    handkit-eval ckpt_path=... data=pose3d_folder data.root=/data/rhd_unified protocol=rhd
    handkit-eval backend=mediapipe protocol=freihand data=pose3d_folder data.root=DIR
    handkit-eval trainer=cpu ckpt_path=...    # any run (a DDP / multi-GPU one too) on this machine's CPU
footer: |
  handkit-eval --cfg job [overrides] prints the composed config only; --hydra-help: Hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
  protocol:  as_trained (default), do_ed, egohands, freihand, oxford, rhd, rhd_minimal_hand
  data:      detection_folder, gestures_folder, gestures_synth, pose3d_folder, synth_crops, synth_scenes
             (default: the run's own data config)
  trainer:   cpu, ddp, ddp_cpu, default, gpu  (default: one process; not the run's trainer)
  paths:     default

  == Settings often changed (key=value) ==
  ckpt_path=FILE  split=train|val|test|<dataset split>  inference.precision=fp32|bf16|auto
  backend=mediapipe|handkit  show_warnings=true (the library warnings handkit hides)

  == Config ==
  $CONFIG
  ${hydra.help.footer}
