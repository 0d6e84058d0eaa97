# ruig-export ckpt_path=CKPT output=restorer.onnx  (needs: pip install "ruig[onnx]")
# The settings, their defaults and what they mean: ruig.cli.export.ExportConfig (the one place
# they are written); `ruig-export --cfg job` prints them. This file sets only Hydra's own behaviour.
defaults:
  - export_schema
  - _self_
  - override hydra/job_logging: stdout   # no log file left in the working folder

hydra:
  run:
    dir: .
  output_subdir: null
