# @package _global_
# An Optuna search over 3DHandPoseNet's training recipe (pip install -e ".[optuna]"):
#   handkit-train hparams_search=pose3d_optuna experiment=pose3d_full preset=cpu
#   handkit-train hparams_search=pose3d_optuna experiment=pose3d_full preset=cpu hydra.sweeper.n_trials=50 \
#       hydra.sweeper.storage=sqlite:///runs/optuna.db       # a study that survives (and resumes after) a stop
# Each trial is one handkit-train run (runs/multirun/<date>/<n>_<experiment>/); main() returns
# optimized_metric of its best checkpoint, and the sweep folder gets optimization_results.yaml.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optimized_metric: val/auc_20_50   # 3D PCK AUC 20-50 mm on the validation split (maximised)

hydra:
  mode: MULTIRUN
  sweeper:
    direction: maximize
    study_name: pose3d
    storage: null        # in memory; sqlite:///FILE keeps the study
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: ${seed}
      n_startup_trials: 10   # random trials before TPE models the objective
    params:
      task.optimizer.lr: tag(log, interval(1e-4, 1e-2))
      task.loss.lambda_hm: tag(log, interval(0.01, 1.0))
      task.loss.lambda_dir: interval(0.0, 0.5)
      task.loss.lambda_len: tag(log, interval(1e-4, 1e-2))
