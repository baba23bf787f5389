# handkit-eval ckpt_path=runs/.../checkpoints/last.ckpt [data=...] [split=test]
# Rebuilds the network, task and data from the run's saved config.yaml (in a folder above the
# checkpoint), evaluates one split and writes metrics.json in the output folder.
defaults:
  - paths: default
  - hydra: default
  - data: null           # a data config (e.g. data=synth_crops); default: the run's own data config
  - protocol: as_trained # pose: rhd | rhd_minimal_hand | freihand | do_ed; detection: egohands | oxford; or single keys
  - _self_

ckpt_path: ???
split: test
seed: 0
