"""Do rendered training samples look like real underwater photographs? Per-image statistics
of both, as JSON, and one figure with both distributions.

Statistics per image (CIELab via kornia, D65): mean a*, mean b*, contrast = std of L*, the
mean R/G and B/G ratios of the linear channels (how strongly red is attenuated), and
chroma_noise: the fine detail of the chroma against that of the luma (mean |x - blur(x)|
of YCbCr's Cb and Cr over that of Y, a Gaussian of std 1 px; kornia), which sensor noise
raises and a camera's chroma denoising and subsampling lower.

    python scripts/realism_stats.py --real ../shared/data/real_underwater --n 400 \
        --source mix --out realism.png [--preset default|realistic] [key=value sampler overrides]

The real folder must not be a benchmark used for model selection (real_underwater/ is
the intended one; its references are skipped).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import kornia
import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.data.dataset import Augment, UnderwaterDataset  # noqa: E402
from ruig.data.splits import make_sources  # noqa: E402
from ruig.data.sampling import ParameterSampler, SamplerConfig  # noqa: E402
from ruig.io import PHOTO_SUFFIXES, atomic_output, read_photo  # noqa: E402
from ruig.render import Stages  # noqa: E402
from ruig.render.functional import srgb_to_linear  # noqa: E402

SHARED = Path(os.environ.get("RUIG_SHARED", Path(__file__).resolve().parents[2] / "shared"))


def image_stats(x: torch.Tensor) -> dict:
    """x: (B, 3, H, W) sRGB in [0, 1] -> per-image statistics (lists)."""
    lab = kornia.color.rgb_to_lab(x.clamp(0, 1))
    lin = srgb_to_linear(x.clamp(0, 1)).mean(dim=(-2, -1)).clamp_min(1e-4)
    ycc = kornia.color.rgb_to_ycbcr(x.clamp(0, 1))
    detail = (ycc - kornia.filters.gaussian_blur2d(ycc, (7, 7), (1.0, 1.0), border_type="replicate")).abs().mean(dim=(-2, -1))
    chroma_noise = detail[:, 1:].mean(1) / detail[:, 0].clamp_min(1e-6)
    return {"lightness": lab[:, 0].mean(dim=(-2, -1)).tolist(), "a": lab[:, 1].mean(dim=(-2, -1)).tolist(), "b": lab[:, 2].mean(dim=(-2, -1)).tolist(),
            "contrast": lab[:, 0].flatten(1).std(dim=1).tolist(),
            "r_over_g": (lin[:, 0] / lin[:, 1]).tolist(), "b_over_g": (lin[:, 2] / lin[:, 1]).tolist(),
            "chroma_noise": chroma_noise.tolist()}


def real_stats(folder: Path, size: int) -> dict:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES and "_reference" not in p.stem)
    xs = []
    for f in files:
        x = torch.from_numpy(read_photo(f)[0]).permute(2, 0, 1)[None]
        xs.append(F.interpolate(x, (size, size), mode="bilinear", antialias=True, align_corners=False))
    return image_stats(torch.cat(xs)) | {"n": len(files)}


PRESETS = {
    # The sampler's defaults as shipped before the realism measurement.
    "old": dict(depth_m=(0.5, 20.0), optical_depth=(0.2, 3.0), exposure_target=(0.10, 0.25)),
    # SamplerConfig() as it is now.
    "default": {},
    # conf/physics/realistic.yaml (the shipped restorer's): the defaults without 7C and 9C,
    # with real cameras' white-balance spread.
    "realistic": dict(water_types=("I", "IA", "IB", "II", "III", "1C", "3C", "5C"), wb_log_sigma=0.35),
}


def rendered_stats(source: str, source_kwargs: dict, sampler_kw: dict, n: int, size: int, seed: int) -> dict:
    train, _, _ = make_sources(source, **source_kwargs)
    ds = UnderwaterDataset(train, ParameterSampler(SamplerConfig(**sampler_kw)), seed=seed,
                           augment=Augment(int(size * 1.15), size, True), stages=Stages(), length=n)
    xs = torch.stack([ds[i]["degraded"] for i in range(n)])
    return image_stats(xs) | {"n": n}, xs[:24]


def summary(stats: dict) -> dict:
    return {k: [round(float(np.mean(v)), 3), round(float(np.std(v)), 3)] for k, v in stats.items() if k != "n"}


def plot(real: dict, rendered: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    colours = ["tab:orange", "tab:green", "tab:purple"]
    for (name, st), c in zip(rendered.items(), colours):
        axes[0].scatter(st["a"], st["b"], s=6, alpha=0.35, color=c, label=f"rendered: {name} (n={st['n']})")
        axes[1].hist(st["contrast"], bins=30, range=(0, 40), density=True, alpha=0.4, color=c, label=f"rendered: {name}")
        axes[2].hist(np.log10(st["r_over_g"]), bins=30, range=(-2.5, 1), density=True, alpha=0.4, color=c,
                     label=f"rendered: {name}")
    axes[0].scatter(real["a"], real["b"], s=30, color="black", marker="x", label=f"real photographs (n={real['n']})")
    axes[1].hist(real["contrast"], bins=30, range=(0, 40), density=True, histtype="step", lw=2, color="black",
                 label="real photographs")
    axes[2].hist(np.log10(real["r_over_g"]), bins=30, range=(-2.5, 1), density=True, histtype="step", lw=2,
                 color="black", label="real photographs")
    axes[0].set(xlabel="mean a* (CIELab)", ylabel="mean b* (CIELab)", title="Per-image mean chromaticity")
    axes[1].set(xlabel="std of L* (CIELab)", ylabel="density", title="Per-image contrast")
    axes[2].set(xlabel="log10 mean R / mean G (linear RGB)", ylabel="density", title="Red attenuation")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_output(path) as tmp:  # no half-written figure
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, default=SHARED / "data" / "real_underwater")
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--source", default="mix")
    ap.add_argument("--presets", default="old,default,realistic", help="comma-separated: " + ", ".join(PRESETS))
    ap.add_argument("--try", dest="try_", default=None, help="an extra preset as JSON of SamplerConfig fields")
    ap.add_argument("--out", type=Path, default=Path("realism.png"))
    ap.add_argument("--samples-out", type=Path, default=None, help="also write a grid of rendered samples")
    args = ap.parse_args()
    data = SHARED / "data"
    kwargs = {"mix": dict(photo_dirs=[str(data / "inair_kodak"), str(data / "inair_bsds")],
                          rgbd_dirs=[str(data / "rgbd"), str(data / "rgbd_slambook")]),
              "nyu": dict(path=str(data / "rgbd" / "nyu_depth_v2_labeled_TINY_CONSTRUCTED.mat")),
              "embedded": dict(n_train=64, scene_height=240, scene_width=320)}[args.source]
    real = real_stats(args.real, args.size)
    rendered, grids = {}, {}
    if args.try_:
        PRESETS["try"] = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(args.try_).items()}
        args.presets += ",try"
    for name in args.presets.split(","):
        rendered[name], grids[name] = rendered_stats(args.source, kwargs, PRESETS[name], args.n, args.size, args.seed)
    plot(real, rendered, args.out)
    if args.samples_out:
        from ruig.io import label_tile, write_image

        rows = [torch.cat([label_tile(t, f"{k}") for t in grids[k].view(3, 8, 3, args.size, args.size)[i]], 2)
                for k in grids for i in range(3)]  # each tile captioned with its sampler preset
        write_image(args.samples_out, (torch.cat(rows, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    print(json.dumps({"source": args.source, "size": args.size, "real": summary(real) | {"n": real["n"], "folder": str(args.real)},
                      "rendered": {k: summary(v) | {"n": v["n"]} for k, v in rendered.items()},
                      "figure": str(args.out)}).replace("}, ", "},\n "))


if __name__ == "__main__":
    main()
