# The embedded default: Middlebury Motorcycle + procedural scenes (no download).
# Every key is an argument of the data module (physics and seed come from their own groups).
_target_: ruig.data.UnderwaterDataModule
source: embedded
source_kwargs:
  n_train: 64
  n_val: 8
  n_test: 8
load_size: 286   # pix2pix: resize to 286, random crop 256, flip
crop_size: 256
flip: true
grey_balance: [0.0, 0.0]  # strength range of a gray-world balance of the clean crop (ruig.data.dataset.Augment)
grey_balance_scope: crop  # the balance's gains from the crop, its whole frame (frame), or its non-water pixels (subject)
grey_balance_norm: 1.0    # frame balance's Minkowski norm: 1 gray world, 6 shades of grey
stretch: 0.0              # 0-1: auto-levels of the clean crop from its frame's 1st/99th luma percentiles
stretch_black: null       # 0-1: the black point's own strength (null: stretch's)
saturation: [1.0, 1.0]    # [low, high]: the clean crop's CIELab chroma scaled by a factor drawn from it
batch_size: 1    # per device; the global batch is batch_size x devices x num_nodes
num_workers: 2
train_length: null   # samples per epoch (null: one per source frame)
unpaired_dirs: []     # real degraded photographs for model.losses.real_colour (their training part only)
unpaired_clean_dirs: []  # clean photographs with SUIM masks in masks/: the colours per class it asks for
render_on: cpu       # cpu (in the workers) | device (after the batch transfer)
render_backend: auto  # auto (the CPU kernel where it serves, else the torch stages) | kernel | torch (ruig.render.render)
