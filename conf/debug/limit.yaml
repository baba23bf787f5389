# @package _global_
# handkit-train debug=limit preset=cpu: 3 short epochs (a few batches of each split), to see the
# whole loop (validation, checkpoints, test, metrics.json) in minutes.
defaults:
  - default
trainer:
  max_epochs: 3
  max_steps: -1
  limit_train_batches: 5
  limit_val_batches: 2
  limit_test_batches: 2
  val_check_interval: 1.0
  check_val_every_n_epoch: 1
