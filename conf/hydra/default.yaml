run:
  dir: ${paths.runs_dir}/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}_${oc.select:experiment_name,run}
sweep:
  dir: ${paths.runs_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${oc.select:experiment_name,run}
job:
  chdir: false
job_logging:
  root:
    level: INFO
