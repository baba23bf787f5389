# @package _global_
# handkit-train debug=overfit preset=cpu: 100 epochs of one fixed training batch (shuffling off),
# validated every 10; the training loss should fall far below its start. A model that cannot overfit
# one batch has a bug. More batches: trainer.overfit_batches=3.
defaults:
  - default
trainer:
  overfit_batches: 1
  max_epochs: 100
  max_steps: -1
  val_check_interval: 1.0
  check_val_every_n_epoch: 10
