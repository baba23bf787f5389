# handkit-train: compose a DataModule, a network, a LightningModule task and a Trainer.
#   handkit-train experiment=pose3d_full preset=cpu          # shrunk widths / input: minutes on 2 CPU cores
#   handkit-train experiment=pose3d_full                     # paper sizes (SPEC §7): a GPU's job
#   handkit-train -m experiment=pose3d_baseline,pose3d_cascade,pose3d_bone,pose3d_full preset=cpu
defaults:
  - data: synth_crops
  - fusion: null        # detection data: rgb | depth | fusion1 | fusion2 | fusion3 (paper B Table V)
  - model: pose3dnet
  - task: pose3d
  - trainer: default
  - logger: csv_tensorboard
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  - preset: paper
  - optional preset_task@_global_: ${preset}_${task}     # per-task part of the preset
  - optional preset_model@_global_: ${preset}_${model}   # per-network part of the preset
  - optional preset_data@_global_: ${preset}_${data}     # the synthetic data a preset generates
  - _self_
  - hparams_search: null  # pose3d_optuna: an Optuna sweep of optimized_metric (pip install -e ".[optuna]")
  - debug: null           # fdr | overfit | limit | profiler: quick checks, written to runs/debug/ (last: they win)
  - override hydra/help: train

experiment_name: ${hydra:runtime.choices.experiment}
seed: 0
ckpt_path: null          # resume training from this checkpoint (weights, optimiser, schedule, step)
init_from: null          # fine-tune: a new run from this handkit checkpoint's network weights only
test_after_fit: true     # run the test split with the best/last weights and write metrics.json
float32_matmul_precision: high
optimized_metric: ${task.monitor}  # what main() returns to a sweeper: this metric of the best checkpoint's validation
show_warnings: false     # true: show the library warnings handkit hides as harmless (handkit.cli.common.KNOWN_WARNINGS)
