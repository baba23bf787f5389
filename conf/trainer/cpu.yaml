# Smoke preset for 2 CPU cores: bf16 autocast where the CPU has native bf16 (AMX / AVX512-BF16).
defaults:
  - default
  - _self_
accelerator: cpu
precision: ${handkit_cpu_precision:}
max_epochs: -1
max_steps: 800
val_check_interval: 100        # validate every 100 training steps, across epoch boundaries
check_val_every_n_epoch: null
log_every_n_steps: 20
