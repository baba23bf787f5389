# Weights & Biases (pip install wandb; `wandb login` once, or logger.wandb.offline=true and
# `wandb sync` later), beside the CSV log. Its files go to <run folder>/wandb/.
defaults:
  - csv
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: handkit
  name: ${oc.select:experiment_name,run}
  save_dir: ${paths.output_dir}
  offline: false
  log_model: false       # checkpoints stay in the run folder; true uploads them as artifacts
  group: ""
  tags: []
