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
# Videos (mp4, mov, mkv, avi, flv, m4v): H.264 out, same rate, frame count, size, rotation, audio.
crf: 18                 # x264 quality, 0-51, lower is better (18: visually lossless for most footage)
preset: veryfast        # x264 speed preset (ultrafast ... veryslow): slower presets give smaller files
smooth_s: 0.5           # the restorer's transforms averaged over this many seconds (Gaussian sigma; 0: off)
network_every: 2        # run the network on every n-th frame (the smoothing fills the rest; 1: every frame)
cut_threshold: 0.15     # scene cut: mean thumbnail change (sRGB, 0-1) above this restarts the smoothing
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
