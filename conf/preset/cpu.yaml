# @package _global_
# Smoke preset for 2 CPU cores: the CPU trainer here; the shrunk widths, input sizes and step
# budgets of each task live in preset_task/cpu_<task>.yaml (chosen from ${preset}_${task}), and
# network-specific parts in preset_model/cpu_<model>.yaml.
defaults:
  - override /trainer: cpu
