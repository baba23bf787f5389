# Aim (pip install aim), beside the CSV log. The repository (.aim/) is the run folder; `aim up
# --repo runs/train/<run>` shows it, or logger.aim.repo=$PWD/runs gathers every run in one.
defaults:
  - csv
aim:
  _target_: aim.pytorch_lightning.AimLogger
  repo: ${paths.output_dir}
  experiment: ${oc.select:experiment_name,run}
  train_metric_prefix: train/
  val_metric_prefix: val/
  test_metric_prefix: test/
  system_tracking_interval: null   # seconds between CPU / GPU usage samples; null: none
  capture_terminal_logs: false
