root_dir: ${oc.env:HANDKIT_ROOT,.}
data_dir: ${paths.root_dir}/data
runs_dir: ${paths.root_dir}/runs
output_dir: ${hydra:runtime.output_dir}
