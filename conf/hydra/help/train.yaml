# handkit-train --help (conf/train.yaml selects it). tests/test_app_help.py checks that it lists
# every group of the app with all its options: a new option file goes here too.
app_name: handkit-train
header: |
  handkit-train: fit a task (DataModule + network + LightningModule) from the composed config, test
  the best checkpoint and write the run folder runs/train/<date>_<experiment>/ (config.yaml,
  checkpoints/, CSV / TensorBoard logs, metrics.json).

  Usage: handkit-train [group=option ...] [key=value ...]      (-m: a sweep over comma lists)
    handkit-train experiment=pose3d_full preset=cpu         # minutes on 2 CPU cores
    handkit-train experiment=pose3d_full                    # paper sizes (SPEC §7): a GPU's job
    handkit-train -m experiment=pose3d_baseline,pose3d_full preset=cpu
    handkit-train experiment=pose3d_full ckpt_path=runs/train/<run>/checkpoints/last.ckpt   # resume
    handkit-train experiment=pose3d_full data=pose3d_folder data.root=DIR \
        init_from=runs/train/<run>/checkpoints/last.ckpt    # fine-tune: the network's weights, a fresh schedule
    handkit-train debug=fdr preset=cpu                      # one batch through everything
footer: |
  handkit-train --cfg job [overrides] prints the composed config only; --hydra-help: Hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
  experiment:     cls_depth, cls_handclasnet, cls_rgb, det_centernet, det_duhandlocnet,
                  det_duhandlocnet_nobio, det_duhandlocnet_sides, det_fusion, det_handdetnet,
                  pose3d_baseline, pose3d_bone, pose3d_cascade, pose3d_full    (one file per ablation)
  preset:         paper (default, SPEC §7 sizes) | cpu (shrunk for 2 CPU cores: minutes) |
                  cpu_converge (2 CPU cores, about an hour a run: converges)
  data:           detection_folder, gestures_folder, gestures_synth, pose3d_folder, synth_crops, synth_scenes
  fusion:         depth, fusion1, fusion2, fusion3, rgb    (RGB-D inputs of detection data)
  model:          centernet, duhandlocnet, handclasnet, handdetnet, pose3dnet
  task:           detection, gesture, pose3d
  trainer:        cpu, ddp, ddp_cpu, default, gpu
  logger:         aim, csv, csv_tensorboard (default), mlflow, wandb
  callbacks:      default
  paths:          default
  debug:          fdr, limit, overfit, profiler    (quick checks in runs/debug/; default is their shared part)
  hparams_search: pose3d_optuna    (an Optuna sweep: pip install -e ".[optuna]")

  == Settings often changed (key=value) ==
  seed=0  data.root=DIR  data.batch_size=N  trainer.max_steps=N  trainer.max_epochs=N  ckpt_path=FILE  init_from=FILE
  show_warnings=true (the library warnings handkit hides)  optimized_metric=val/...  test_after_fit=false

  == Config ==
  $CONFIG
  ${hydra.help.footer}
