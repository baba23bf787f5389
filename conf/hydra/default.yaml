run:
  dir: ${paths.runs_dir}/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}_${oc.select:experiment_name,run}
sweep:
  dir: ${paths.runs_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${oc.select:experiment_name,run}
job:
  chdir: false
job_logging:             # console + <run folder>/<app>.log (Hydra's default handlers)
  root:
    level: INFO
  loggers:               # Lightning gives its loggers console handlers of their own (and stops two of
    lightning:           # them propagating) when imported before logging is set up; listing them here
      propagate: true    # drops those handlers, so their lines reach the root's console and log file once
    lightning.pytorch:
      propagate: true
    lightning.fabric:
      propagate: true
