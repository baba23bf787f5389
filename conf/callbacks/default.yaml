model_checkpoint:
  _target_: handkit.cli.callbacks.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: null           # null: step000800.ckpt on a step-limited run (max_epochs -1), epoch003.ckpt otherwise
  auto_insert_metric_name: false
  save_last: true
  save_top_k: 1
  monitor: ${task.monitor}
  mode: max
progress:
  _target_: handkit.cli.callbacks.StepProgressBar   # "Steps 300/800" on a step-limited run, epochs otherwise
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
