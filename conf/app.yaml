# ruig-app [ckpt_path=CKPT or weights.safetensors] [port=7860]: a local page to try the restorer
defaults:
  - app_schema
  - _self_
  - override hydra/job_logging: stdout   # no app.log left in the working folder

ckpt_path: null         # null: the restorer shipped in the package (ruig/weights/)
host: 127.0.0.1         # only this computer can open the page
port: 7860              # 0: any free port
open_browser: true      # open the page in the default browser
max_upload_mb: 512      # larger uploads are refused with a message on the page
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
