# @package _global_
# Smoke preset for 2 CPU cores: the CPU trainer here; the shrunk widths, input sizes and step
# budgets of each task live in preset_task/cpu_<task>.yaml, chosen from ${preset}_${task}.
defaults:
  - override /trainer: cpu
