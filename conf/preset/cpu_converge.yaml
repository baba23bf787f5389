# @package _global_
# Converge preset for 2 CPU cores: runs that finish inside an hour each and converge on the
# realistic synthetic data (data.synth.renderer=mesh): the per-task recipes live in
# preset_task/cpu_converge_<task>.yaml, the networks in preset_model/cpu_converge_<model>.yaml and
# the data in preset_data/cpu_converge_<data>.yaml. The shipped models (handkit/pretrained/, make
# pretrained) are trained with it. preset=cpu stays the minutes-long smoke preset.
defaults:
  - override /trainer: cpu
