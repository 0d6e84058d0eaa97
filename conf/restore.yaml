# ruig-restore input=FILE_OR_DIR output=DIR [ckpt_path=CKPT or weights.safetensors]
defaults:
  - restore_schema
  - _self_
  - override hydra/job_logging: stdout   # no restore.log left in the working folder

ckpt_path: null         # null: the restorer shipped in the package (ruig/weights/)
input: ???
output: ???
recursive: false
overwrite: false        # replace existing outputs (inputs are never overwritten)
tile: 512               # tile size (pixels) for large images; memory is bounded by it
overlap: 64             # blended overlap between tiles
tiles_per_batch: 4
device: auto            # auto | cpu | cuda
train_mode: false       # pix2pix's test-time behaviour (batch statistics, dropout); default eval
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
