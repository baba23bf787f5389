# @package _global_
# handkit-train debug=profiler preset=cpu: one epoch (with its validation) under Lightning's simple
# profiler; the time per hook (data loading, training step, optimizer, validation) goes to
# fit-profile.txt in the run folder.
defaults:
  - default
trainer:
  max_epochs: 1
  max_steps: -1
  val_check_interval: 1.0
  check_val_every_n_epoch: 1
  profiler:
    _target_: lightning.pytorch.profilers.SimpleProfiler
    dirpath: ${paths.output_dir}
    filename: profile
