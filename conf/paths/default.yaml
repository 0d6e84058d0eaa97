log_dir: logs                          # relative to the working directory
output_dir: ${hydra:runtime.output_dir}
