# ruig-export ckpt_path=CKPT output=restorer.onnx  (needs: pip install "ruig[onnx]")
defaults:
  - export_schema
  - _self_
  - override hydra/job_logging: stdout   # no export.log left in the working folder

ckpt_path: ???
output: ???
opset: 17
check: true        # compare with the PyTorch output in onnxruntime when it is installed
hydra:
  run:
    dir: .
  output_subdir: null
