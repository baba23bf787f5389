# @package _global_
# What every debug= config shares: runs land in runs/debug/ (beside, not among, the real runs that
# handkit-report reads), on the CPU in fp32, with every library warning shown and anomaly detection on.
trainer:
  accelerator: cpu
  devices: 1
  precision: 32-true
  detect_anomaly: true   # a NaN / Inf in the backward pass raises, naming the op
  log_every_n_steps: 1
data:
  num_workers: 0         # errors surface in the main process
show_warnings: true
hydra:
  run:
    dir: ${paths.runs_dir}/debug/${now:%Y-%m-%d_%H-%M-%S}_${hydra.runtime.choices.debug}_${oc.select:experiment_name,run}
  sweep:
    dir: ${paths.runs_dir}/debug/multirun/${now:%Y-%m-%d_%H-%M-%S}
