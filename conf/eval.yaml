# handkit-eval ckpt_path=runs/.../checkpoints/last.ckpt [data=...] [split=test]
# Rebuilds the network, task and data from the run's saved config.yaml (in a folder above the
# checkpoint), evaluates one split and writes metrics.json in the output folder.
defaults:
  - paths: default
  - hydra: default
  - data: null           # a data config (e.g. data=synth_crops); default: the run's own data config
  - _self_

ckpt_path: ???
split: test
# Overrides of the task's metric settings; null keeps the run's own. e.g. protocol.alignment=procrustes
protocol:
  alignment: null        # none | root_scale | root_ratio | procrustes | centroid_scale
seed: 0
