"""Real colour without references: per SUIM class, open water and haze on real degraded
photographs, against the colours of clean underwater photographs.

Real degraded photographs (``real_degraded/``: blue, green and teal casts, haze) have no
references, but most have SUIM class masks, and so do the clean photographs of
``clean_underwater/``. A restorer that gives natural colours should give each class about
the colourfulness it has in clean photographs (fish, reefs, plants, divers, sea floor), keep
open water the hue of clean open water (blue or green, not grey), and lift haze: the
output's dark channel lower than the input's and its lightness spread wider.

- :func:`held_out`: the fixed fifth of a folder that training never uses (by file name);
- :func:`class_masks`: SUIM's colour-coded masks -> one boolean mask per class;
- :func:`clean_statistics`: each class's mean chroma (and open water's mean a*, b*) over
  clean photographs;
- :func:`colour_report`: per method, the ratios to the clean statistics, open water's hue
  difference, the haze measures and pass / fail against the targets.

Written by hand: no library scores restored colours per semantic class against another set.
"""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import kornia
import numpy as np
import torch
import torch.nn.functional as F

from ruig.errors import InputFileError

#: SUIM's colour code (R, G, B bits) -> class code.
SUIM_CODES = {(0, 0, 0): "BW", (0, 0, 1): "HD", (0, 1, 0): "PF", (0, 1, 1): "WR",
              (1, 0, 0): "RO", (1, 0, 1): "RI", (1, 1, 0): "FV", (1, 1, 1): "SR"}
#: The classes whose chroma is compared (fish, reefs, plants, divers, sea floor).
SUBJECT_CLASSES = ("FV", "RI", "PF", "HD", "SR")
#: Targets: subject chroma within this ratio of clean photographs'; open water's hue within
#: this many degrees and its chroma at least this share.
CHROMA_RANGE, WATER_HUE_DEG, WATER_CHROMA_MIN = (0.85, 1.15), 30.0, 0.6
#: A photograph counts as hazy when the median of its dark channel (the minimum of R, G, B
#: over a 15 px patch, at the working size) is at least this.
HAZY_DARK = 0.25
#: Pixels of a class fewer than this in a photograph are not counted (stray edge pixels).
MIN_CLASS_PIXELS = 64


def held_out(name: str, parts: int = 5) -> bool:
    """True for the fixed ``1/parts`` of photographs, by a CRC-32 of the file's stem, that
    training never uses (the same for any listing order, machine or run)."""
    return zlib.crc32(Path(name).stem.encode()) % parts == 0


def class_codes(mask_rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 SUIM mask -> (H, W) int8 class codes 0-7 (the R, G, B bits, each channel
    thresholded at 128, read as a binary number; :data:`SUIM_CODES`)."""
    bits = (np.asarray(mask_rgb)[..., :3] >= 128).astype(np.int8)
    return bits[..., 0] * 4 + bits[..., 1] * 2 + bits[..., 2]


def class_masks(mask_rgb: np.ndarray) -> dict[str, np.ndarray]:
    """(H, W, 3) uint8 SUIM mask -> {class code: (H, W) bool}; each channel thresholded at 128."""
    code = class_codes(mask_rgb)
    return {name: code == (r * 4 + g * 2 + b) for (r, g, b), name in SUIM_CODES.items()}


def mask_of(photo: Path) -> Path | None:
    """``masks/STEM.png`` beside ``photo``, or None."""
    m = photo.parent / "masks" / f"{photo.stem}.png"
    return m if m.is_file() else None


def working_copy(x: torch.Tensor, long_side: int) -> torch.Tensor:
    """(3, H, W) -> the same with its long side at most ``long_side`` (antialiased bilinear)."""
    h, w = x.shape[-2:]
    scale = long_side / max(h, w)
    if scale >= 1:
        return x
    size = (max(1, round(h * scale)), max(1, round(w * scale)))
    return F.interpolate(x[None], size, mode="bilinear", antialias=True, align_corners=False)[0].clamp(0, 1)


def _read(photo: Path, long_side: int) -> tuple[torch.Tensor, dict[str, np.ndarray] | None]:
    """A photograph at the working size, and its class masks at that size (None without)."""
    from ruig.io import read_photo

    native = read_photo(photo)[0]
    x = working_copy(torch.from_numpy(native).permute(2, 0, 1), long_side)
    mpath = mask_of(photo)
    if mpath is None:
        return x, None
    mask = read_photo(mpath)[0]
    if mask.shape[:2] != native.shape[:2]:
        raise InputFileError(mpath, f"is {mask.shape[1]}x{mask.shape[0]}, not the size of {photo.name} "
                                    f"({native.shape[1]}x{native.shape[0]})")
    m = torch.from_numpy(np.ascontiguousarray(mask)).permute(2, 0, 1)[None].float()
    m = F.interpolate(m, tuple(x.shape[-2:]), mode="nearest")[0]  # read_photo's [0, 1]: threshold at 0.5
    return x, class_masks((m.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))


def dark_channel(x: torch.Tensor, patch: int = 15) -> torch.Tensor:
    """(3, H, W) sRGB -> (H, W): the minimum of R, G, B over a ``patch`` px square (He et al.)."""
    low = x.min(dim=0, keepdim=True).values[None]
    return (-F.max_pool2d(-low, patch, stride=1, padding=patch // 2))[0, 0]


def water_kind(lab: torch.Tensor) -> str:
    """The cast of a (3, H, W) CIELab photograph by the hue of its mean a*, b*: green, teal,
    blue, or warm (red to yellow)."""
    hue = math.degrees(math.atan2(float(lab[2].mean()), float(lab[1].mean()))) % 360
    if 90 <= hue < 165:
        return "green"
    if 165 <= hue < 230:
        return "teal"
    if 230 <= hue < 330:
        return "blue"
    return "warm"


def _class_values(lab: torch.Tensor, masks: dict[str, np.ndarray]) -> dict[str, tuple[float, ...]]:
    """Per class with enough pixels: (mean chroma, mean a*, mean b*), then the same three of
    each pixel's a*, b* taken from the photograph's mean a*, b* (cast-free: the class's colour
    against the rest of the photograph, whatever cast the whole keeps)."""
    out = {}
    chroma = lab[1:].norm(dim=0)
    rel = lab[1:] - lab[1:].mean(dim=(1, 2), keepdim=True)
    chroma_rel = rel.norm(dim=0)
    for name, m in masks.items():
        mt = torch.from_numpy(m)
        if int(mt.sum()) < MIN_CLASS_PIXELS:
            continue
        out[name] = (float(chroma[mt].mean()), float(lab[1][mt].mean()), float(lab[2][mt].mean()),
                     float(chroma_rel[mt].mean()), float(rel[0][mt].mean()), float(rel[1][mt].mean()))
    return out


def hue_deg(a: float, b: float) -> float:
    return math.degrees(math.atan2(b, a)) % 360


def _summarise(per_class: dict[str, list]) -> dict:
    """{class: [(chroma, a, b, chroma_rel, a_rel, b_rel), ...]} -> {class: {n, chroma, a, b,
    hue_deg, chroma_rel, a_rel, b_rel}} (means over photographs; ``*_rel``: cast-free, see
    :func:`_class_values`)."""
    out = {}
    for name, vals in per_class.items():
        if not vals:
            continue
        c, a, b, cr, ar, br = (float(np.mean([v[i] for v in vals])) for i in range(6))
        out[name] = {"n": len(vals), "chroma": c, "a": a, "b": b, "hue_deg": hue_deg(a, b),
                     "chroma_rel": cr, "a_rel": ar, "b_rel": br}
    return out


def clean_statistics(folder: Path, long_side: int = 256, progress=None) -> dict:
    """Each SUIM class's mean chroma, a*, b* and hue over the masked clean photographs of
    ``folder`` (the mean over photographs of each photograph's class mean)."""
    from ruig.io import PHOTO_SUFFIXES

    if not Path(folder).is_dir():
        raise InputFileError(Path(folder), "no such folder of clean photographs")
    photos = [p for p in sorted(Path(folder).iterdir()) if p.suffix.lower() in PHOTO_SUFFIXES and mask_of(p)]
    if not photos:
        raise InputFileError(Path(folder), "holds no photograph with a SUIM mask in masks/")
    per_class: dict[str, list] = {name: [] for name in SUIM_CODES.values()}
    darkest = []
    for p in (progress(photos) if progress else photos):
        x, masks = _read(p, long_side)
        lab = kornia.color.rgb_to_lab(x[None])[0]
        darkest.append(float(x.min(dim=0).values.median()))
        for name, v in _class_values(lab, masks).items():
            per_class[name].append(v)
    return {"photos": len(photos), "classes": _summarise(per_class),
            "median_darkest_channel": float(np.median(darkest))}


def degraded_photos(folder: Path, part: str = "held_out") -> list[Path]:
    """The photographs of ``folder`` (masks left out): ``held_out`` (the fixed fifth), ``train``
    (the rest) or ``all``."""
    from ruig.io import PHOTO_SUFFIXES

    if not Path(folder).is_dir():
        raise InputFileError(Path(folder), "no such folder of real degraded photographs")
    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in PHOTO_SUFFIXES)
    if part == "held_out":
        files = [p for p in files if held_out(p.name)]
    elif part == "train":
        files = [p for p in files if not held_out(p.name)]
    elif part != "all":
        raise ValueError(f"part must be held_out, train or all, got {part!r}")
    if not files:
        raise InputFileError(Path(folder), f"holds no photographs ({part})")
    return files


def colour_report(methods: dict, photos: list[Path], clean: dict, long_side: int = 256, progress=None) -> dict:
    """Per method (a callable (1, 3, H, W) -> (1, 3, H, W) sRGB; ``"input"`` is added): the
    class chroma ratios to ``clean`` (:func:`clean_statistics`), open water's hue difference
    and chroma ratio, the haze measures on hazy inputs, the median darkest channel and
    per water kind the mean chroma; with pass / fail against the targets."""
    methods = {"input": lambda v: v, **methods}
    per_class = {m: {name: [] for name in SUIM_CODES.values()} for m in methods}
    haze = {m: {"dark_lower": 0, "spread_higher": 0, "dark": [], "std_L": []} for m in methods}
    darkest = {m: [] for m in methods}
    kinds: dict[str, dict[str, list]] = {}
    hazy_n, masked = 0, 0
    for p in (progress(photos) if progress else photos):
        x, masks = _read(p, long_side)
        with torch.no_grad():
            outs = {m: fn(x[None]).clamp(0, 1)[0] for m, fn in methods.items()}
        lab_in = kornia.color.rgb_to_lab(x[None])[0]
        kind = water_kind(lab_in)
        dark_in, std_in = float(dark_channel(x).median()), float(lab_in[0].std())
        hazy = dark_in >= HAZY_DARK
        hazy_n += hazy
        masked += masks is not None
        for m, o in outs.items():
            lab = kornia.color.rgb_to_lab(o[None])[0]
            kinds.setdefault(kind, {}).setdefault(m, []).append(float(lab[1:].norm(dim=0).mean()))
            darkest[m].append(float(o.min(dim=0).values.median()))
            if masks is not None:
                for name, v in _class_values(lab, masks).items():
                    per_class[m][name].append(v)
            if hazy:
                d, s = float(dark_channel(o).median()), float(lab[0].std())
                haze[m]["dark"].append(d)
                haze[m]["std_L"].append(s)
                haze[m]["dark_lower"] += d < dark_in
                haze[m]["spread_higher"] += s > std_in
    ref = clean["classes"]
    report = {"photos": len(photos), "with_masks": masked, "hazy": hazy_n,
              "clean_photos": clean["photos"], "clean": {k: ref[k] for k in (*SUBJECT_CLASSES, "BW") if k in ref},
              "clean_median_darkest_channel": clean.get("median_darkest_channel"),
              "methods": {}}
    for m in methods:
        stats = _summarise(per_class[m])
        row: dict = {"classes": {}}
        ok = True
        for name in SUBJECT_CLASSES:
            if name in stats and name in ref:
                r = stats[name]["chroma"] / ref[name]["chroma"]
                row["classes"][name] = {"n": stats[name]["n"], "chroma": stats[name]["chroma"], "chroma_ratio": r,
                                        "chroma_rel_ratio": stats[name]["chroma_rel"] / ref[name]["chroma_rel"]}
                ok &= CHROMA_RANGE[0] <= r <= CHROMA_RANGE[1]
        row["subjects_pass"] = bool(ok)
        if "BW" in stats and "BW" in ref:
            dh = (stats["BW"]["hue_deg"] - ref["BW"]["hue_deg"] + 180) % 360 - 180
            cr = stats["BW"]["chroma"] / ref["BW"]["chroma"]
            row["open_water"] = {"n": stats["BW"]["n"], "hue_deg": stats["BW"]["hue_deg"], "hue_diff_deg": dh,
                                 "chroma": stats["BW"]["chroma"], "chroma_ratio": cr,
                                 "pass": bool(abs(dh) <= WATER_HUE_DEG and cr >= WATER_CHROMA_MIN)}
        h = haze[m]
        if hazy_n:
            row["hazy"] = {"dark_channel": float(np.mean(h["dark"])), "std_L": float(np.mean(h["std_L"])),
                           "dark_lower_share": h["dark_lower"] / hazy_n, "spread_higher_share": h["spread_higher"] / hazy_n,
                           "pass": bool(h["dark_lower"] == hazy_n and h["spread_higher"] == hazy_n)}
        row["median_darkest_channel"] = float(np.median(darkest[m]))
        row["chroma_by_kind"] = {k: {"n": len(v[m]), "chroma": float(np.mean(v[m]))} for k, v in sorted(kinds.items())}
        report["methods"][m] = row
    return report
