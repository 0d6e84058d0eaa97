"""Does a red subject stay red? The colour of a photograph's reddish pixels after each
restorer, as JSON per method.

The default photograph is frame 60 of ``real_video/noaa_rov_deepsea_coral_640x360.mp4``: an
ROV's lamp lights red sea fans on a dark teal seabed, so the fans are red in the input
itself. The subject is every pixel that is reddish in the input (CIELab a* > ``--min-a``
and a* > |b*|); per method (the input, gray world and each restorer) the script reports the
subject's mean L*, a*, b*, chroma C* and hue angle (of the mean a*, b*; about 0-40 deg for
red to orange, 60-90 deg for beige to yellow) and the mean L* of the whole frame.

    python scripts/subject_colour.py [--ckpt shipped] [--ckpt NAME=path.ckpt ...]
    python scripts/subject_colour.py --photo PHOTO.jpg [--min-a 10]

Written by hand: no library reports a subject's colour under several restorers.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import kornia
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.baselines import gray_world  # noqa: E402
from ruig.errors import InputFileError, RUIGError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RUIG_SHARED", REPO.parent / "shared"))
VIDEO = SHARED / "data" / "real_video" / "noaa_rov_deepsea_coral_640x360.mp4"
FRAME = 60


def video_frame(path: Path, index: int) -> torch.Tensor:
    """Frame ``index`` (0-based) of a video as (1, 3, H, W) sRGB in [0, 1], or a one-line
    :class:`InputFileError` naming the file."""
    from ruig.video import decoded_frames

    count = 0
    for rgb in decoded_frames(path):
        if count == index:
            return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255
        count += 1
    raise InputFileError(path, f"has no frame {index} (it holds {count})")


def subject_mask(lab: torch.Tensor, min_a: float) -> torch.Tensor:
    """(H, W) bool: the reddish pixels of a (3, H, W) CIELab image (a* > ``min_a``, a* > |b*|)."""
    return (lab[1] > min_a) & (lab[1] > lab[2].abs())


def subject_colour(image: torch.Tensor, mask: torch.Tensor) -> dict:
    """The mean CIELab, chroma and hue angle of ``image``'s (1, 3, H, W) pixels under ``mask``,
    and the mean L* of the whole image."""
    lab = kornia.color.rgb_to_lab(image.clamp(0, 1))[0]
    sub = lab[:, mask]
    a, b = float(sub[1].mean()), float(sub[2].mean())
    return {"L": round(float(sub[0].mean()), 1), "a": round(a, 1), "b": round(b, 1),
            "chroma": round(float(sub[1:].norm(dim=0).mean()), 1), "hue_deg": round(math.degrees(math.atan2(b, a)), 0),
            "frame_L": round(float(lab[0].mean()), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo", type=Path, default=None, help="a photograph instead of the ROV clip's frame")
    ap.add_argument("--min-a", type=float, default=10.0, help="a* above which an input pixel is reddish")
    ap.add_argument("--ckpt", action="append", default=None,
                    help="shipped, a path, or NAME=path (repeatable; default: the shipped restorer)")
    args = ap.parse_args()
    from ruig.io import read_photo
    from ruig.lit.checkpoint import named_restorers

    try:
        if args.photo is None:
            if not VIDEO.is_file():
                sys.exit(f"{VIDEO}: not found (set RUIG_SHARED or --photo)")
            x, source = video_frame(VIDEO, FRAME), f"{VIDEO} frame {FRAME}"
        else:
            x = torch.from_numpy(np.ascontiguousarray(read_photo(args.photo)[0])).permute(2, 0, 1)[None]
            source = str(args.photo)
    except RUIGError as err:
        sys.exit(str(err))
    mask = subject_mask(kornia.color.rgb_to_lab(x)[0], args.min_a)
    if not bool(mask.any()):
        sys.exit(f"{source}: no reddish pixels (a* > {args.min_a:g} and a* > |b*|) to follow")
    methods = {"input": x, "gray_world": gray_world(x)}
    try:
        models = named_restorers(args.ckpt or ["shipped"])
    except RUIGError as err:  # a missing or unreadable checkpoint: one line, no traceback
        sys.exit(str(err))
    with torch.no_grad():
        methods.update({name: model(x) for name, model in models.items()})
    out = {"photo": source, "subject_pixels": int(mask.sum()),
           "methods": {k: subject_colour(v, mask) for k, v in methods.items()}}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
