# MLflow, beside the CSV log (pip install -e ".[mlflow]"; the dev extra has it). The default store is
# an SQLite file in the run folder (MLflow's local backend; its plain-file store is in maintenance
# mode), so it works offline. The UI needs the full package (pip install mlflow):
#   mlflow ui --backend-store-uri sqlite:///runs/train/<run>/mlflow.db
# One store for many runs, or a tracking server: logger.mlflow.tracking_uri=sqlite:///$PWD/runs/mlflow.db | http://HOST:5000
defaults:
  - csv
mlflow:
  _target_: lightning.pytorch.loggers.MLFlowLogger
  experiment_name: handkit
  run_name: ${oc.select:experiment_name,run}
  tracking_uri: sqlite:///${paths.output_dir}/mlflow.db
  artifact_location: ${paths.output_dir}/mlartifacts   # only written with log_model: true
  log_model: false       # checkpoints stay in the run folder; true copies them into the store
  tags: null
