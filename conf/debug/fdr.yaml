# @package _global_
# handkit-train debug=fdr [experiment=...]: Lightning's fast_dev_run, one batch each of training,
# validation and test through the whole app (no checkpoint or logger files), to catch wiring errors.
defaults:
  - default
trainer:
  fast_dev_run: true
