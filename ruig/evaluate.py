"""Evaluation: the synthetic benchmark per water type and the real-photograph table.

Synthetic: held-out clean RGB-D rendered for every (water type, vertical depth) with fixed
seeds, physics only and 8-bit output (so the physics inversion is a true oracle); PSNR and
SSIM (torchmetrics) of the input, the baselines, the oracle and the model against the clean
image, per type (the paper's Figure 5) with image grids (Figures 6-7).
Real: photographs restored by the model and the baselines; UCIQE[matlab], UIQM[paper] and
CCF[matlab] per image and on average (the paper's Table 1), at a stated resolution;
PSNR/SSIM where a ``*_reference`` image lies beside an ``*_input`` one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import kornia
import numpy as np
import torch
import torch.nn.functional as F
from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure

from ruig.baselines import apply_baseline, invert_revised_model
from ruig.data.dataset import Augment, UnderwaterDataset
from ruig.data.splits import make_sources
from ruig.data.sampling import ParameterSampler, SamplerConfig
from ruig.errors import InputFileError, InvalidParameterError, RUIGError
from ruig.io import PHOTO_SUFFIXES, atomic_output, label_tile, read_photo, write_image, write_text_atomic
from ruig.metrics import ccf, uciqe, uiqm
from ruig.metrics.ccf import CANNY_VARIANTS
from ruig.metrics.common import check_convention, lab_statistics, quantize_for_metrics
from ruig.optics import batch_optics
from ruig.render import RenderParams, Stages

SYNTHETIC_STAGES = Stages(exposure=False, white_balance=False, noise=False, quantize=True)


def nr_metrics(canny: str = "octave") -> dict:
    """The no-reference metrics of the real benchmark, named with their conventions."""
    check_convention("ccf canny", canny, CANNY_VARIANTS)
    ccf_name = "CCF[matlab]" if canny == "octave" else "CCF[matlab, MATLAB Canny]"
    return {"UCIQE[matlab]": lambda x: uciqe(x, "matlab"), "UIQM[paper]": lambda x: uiqm(x, "paper"),
            ccf_name: lambda x: ccf(x, "matlab", canny=canny, nan_policy="nan")}


def _restorers(model, baselines):
    from ruig.lit.inference import restore_tensor

    out = {"input": lambda x: x}
    for b in baselines:
        out[b] = lambda x, b=b: apply_baseline(b, x[None])[0]
    if model is not None:
        out["model"] = lambda x: restore_tensor(model, x)
    return out


def synthetic_benchmark(model, cfg: dict, baselines, out_dir: Path) -> dict:
    _, _, test = make_sources(cfg["source"], **cfg["source_kwargs"])
    methods = _restorers(model, baselines)
    scores: dict = {}
    grid_rows = []
    for water in cfg["water_types"]:
        per_method = {m: {"psnr": [], "ssim": []} for m in [*methods, "oracle"]}
        for depth in cfg["depths_m"]:
            sampler = ParameterSampler(SamplerConfig(water_types=(water,), depth_m=(depth, depth), min_t_vertical=None,
                                                     optical_depth=None if cfg["optical_depth"] is None
                                                     else (cfg["optical_depth"], cfg["optical_depth"])))
            ds = UnderwaterDataset(test, sampler, seed=cfg["seed"], augment=Augment(None, cfg["crop_size"], False),
                                   stages=SYNTHETIC_STAGES, fixed_params=True)
            for i in range(len(ds)):
                item = ds[i]
                x, y = item["degraded"], item["clean"]
                p = RenderParams.collate([item["params"]])
                optics = batch_optics(p.water, p.camera, p.depth_m)
                outputs = {m: fn(x).clamp(0, 1) for m, fn in methods.items()}
                outputs["oracle"] = invert_revised_model(x[None], item["range_m"][None], optics, p.k_veil)[0]
                for m, o in outputs.items():
                    per_method[m]["psnr"].append(float(peak_signal_noise_ratio(o[None], y[None], data_range=1.0)))
                    per_method[m]["ssim"].append(float(structural_similarity_index_measure(o[None], y[None], data_range=1.0)))
                if i == 0 and depth == cfg["depths_m"][len(cfg["depths_m"]) // 2]:
                    # each tile captioned: water type and depth, method and its PSNR against the clean image
                    tiles = [label_tile(o, f"{water} {depth:g} m  {m}  {per_method[m]['psnr'][-1]:.1f} dB")
                             for m, o in outputs.items()]
                    grid_rows.append((water, tiles + [label_tile(y, f"{water} {depth:g} m  clean")], [*outputs, "clean"]))
        scores[water] = {m: {k: float(np.mean(v)) for k, v in d.items()} for m, d in per_method.items()}
    _plot_per_type(scores, out_dir / "synthetic_psnr_per_type.png")
    _save_grid(grid_rows, out_dir / "synthetic_grid.png")
    return scores


def _plot_per_type(scores: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    waters = list(scores)
    methods = list(next(iter(scores.values())))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, key in zip(axes, ("psnr", "ssim")):
        for m in methods:
            ax.plot(waters, [scores[w][m][key] for w in waters], marker="o", label=m)
        ax.set_title(f"{key.upper()} per water type (synthetic)")
        ax.set_xlabel("Jerlov water type")
        ax.set_ylabel("PSNR (dB)" if key == "psnr" else "SSIM")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _save_grid(rows, path: Path) -> None:
    if not rows:
        return
    strips = [torch.cat(images, 2) for _, images, _ in rows]
    write_image(path, (torch.cat(strips, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))


def _resize(x: torch.Tensor, size: int | None) -> torch.Tensor:
    if size is None:
        return x
    return F.interpolate(x[None], (size, size), mode="bicubic", antialias=True, align_corners=False)[0].clamp(0, 1)


def ciede2000(x: torch.Tensor, y: torch.Tensor) -> float:
    """Mean CIEDE2000 colour difference of two sRGB images (3, H, W) in [0, 1]: CIELab
    (D65) by kornia, the difference formula by colour-science."""
    import colour

    lab = kornia.color.rgb_to_lab(torch.stack([x, y]).clamp(0, 1).float()).permute(0, 2, 3, 1).double().numpy()
    return float(np.mean(colour.difference.delta_E_CIE2000(lab[0], lab[1])))


def read_scenes(path: str | None) -> dict[str, str]:
    """Optional ``file stem prefix,scene`` CSV (``#`` comments): which photographs show
    the same scene, for per-scene spread. Stems not listed are their own scene."""
    if not path:
        return {}
    p = Path(path)
    if not p.is_file():
        raise InputFileError(p, "real.scenes must be a CSV file of `name,scene` lines")
    out = {}
    for n, line in enumerate(p.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [v.strip() for v in line.split(",")]
        if len(parts) != 2 or not all(parts):
            raise InputFileError(p, f"line {n}: expected `name,scene`, got {line!r}")
        out[parts[0]] = parts[1]
    return out


def _scene_of(stem: str, scenes: dict[str, str]) -> str:
    name = stem.replace("_input", "")
    return scenes.get(name, scenes.get(stem, name))


#: Smallest side of a photograph that the metrics can score (SSIM's 11 px window, UIQM's blocks).
MIN_SIDE = 16


def _named(folder: Path, stem: str) -> Path | None:
    """The photograph in ``folder`` whose stem is ``stem``, compared literally (a name such as
    ``x[12]_input.png`` is no pattern); the first in sorted order if several suffixes exist."""
    return next(iter(sorted(p for p in folder.iterdir() if p.stem == stem and p.suffix.lower() in PHOTO_SUFFIXES)),
                None)


def reference_of(photo: Path) -> Path | None:
    """The reference of a real pair's photograph: ``X_reference.*`` beside ``X_input.*`` (the
    stem's last ``_input`` replaced, so ``a_input_2.png`` pairs with ``a_reference_2.*``), or
    None for a photograph without ``_input`` in its name or without a reference."""
    stem = Path(photo).stem
    cut = stem.rfind("_input")
    if cut < 0:
        return None
    return _named(Path(photo).parent, stem[:cut] + "_reference" + stem[cut + len("_input"):])


def _check_real_settings(cfg: dict) -> None:
    size, limit = cfg.get("eval_size"), cfg.get("limit")
    if size is not None and (isinstance(size, bool) or not isinstance(size, int) or size < MIN_SIDE):
        raise InvalidParameterError(f"real.eval_size must be null (native) or an integer >= {MIN_SIDE}, got {size!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise InvalidParameterError(f"real.limit must be null (all) or an integer >= 1, got {limit!r}")


def real_benchmark(model, cfg: dict, baselines) -> dict:
    root = Path(cfg["input"])
    _check_real_settings(cfg)
    if not root.is_dir():
        raise InputFileError(root, "real.input must be a folder of photographs")
    files = sorted(p for p in root.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES and "_reference" not in p.stem)
    if cfg["limit"] is not None:
        files = files[: int(cfg["limit"])]
    if not files:
        raise InputFileError(root, "no photographs found")
    methods = _restorers(model, baselines)
    metrics = nr_metrics(cfg.get("canny", "octave")) if cfg.get("no_reference_metrics", True) else {}
    scenes = read_scenes(cfg.get("scenes"))
    extra = {name: Path(d) for name, d in (cfg["methods"] or {}).items()}
    for name, folder in extra.items():
        if not folder.is_dir():
            raise InputFileError(folder, f"real.methods.{name} must be a folder of that method's outputs")

    def native(path: Path) -> torch.Tensor:
        x = torch.from_numpy(read_photo(path)[0]).permute(2, 0, 1)
        if min(x.shape[-2:]) < MIN_SIDE and cfg["eval_size"] is None:
            raise InputFileError(path, f"{x.shape[-1]}x{x.shape[-2]} is too small to score natively "
                                       f"(at least {MIN_SIDE} px a side; or set real.eval_size)")
        return x

    def same_size(path: Path, y: torch.Tensor, x: torch.Tensor, what: str, photo_name: str) -> torch.Tensor:
        if y.shape[-2:] != x.shape[-2:]:
            raise InputFileError(path, f"{what} is {y.shape[-1]}x{y.shape[-2]} but its photograph {photo_name} is "
                                       f"{x.shape[-1]}x{x.shape[-2]}: pairs must have the same size")
        return _resize(y, cfg["eval_size"])

    def other_output(path: Path, x: torch.Tensor, name: str, photo_name: str) -> torch.Tensor:
        y = native(path)  # another method's output: resized with the photograph, or the same size natively
        if cfg["eval_size"] is not None:
            return _resize(y, cfg["eval_size"])
        return same_size(path, y, x, f"the {name} output", photo_name)

    rows, failed, keep = [], [], []
    for f in files:
        stem, ref_path = f.stem, reference_of(f)
        try:  # the photograph, other methods' outputs for it and its reference: skipped together
            raw = native(f)
            others = {name: other_output(match, raw, name, f.name)
                      for name, folder in extra.items() if (match := _named(folder, stem)) is not None}
            reference = same_size(ref_path, native(ref_path), raw, "the reference", f.name) if ref_path else None
            x = _resize(raw, cfg["eval_size"])
        except RUIGError as err:
            failed.append(str(err))
            continue
        outputs = {m: fn(x).clamp(0, 1) for m, fn in methods.items()} | others
        row = {"file": f.name, "scene": _scene_of(f.stem, scenes), "size": list(x.shape[-2:]), "methods": {}}
        for m, o in outputs.items():
            if metrics:
                levels = quantize_for_metrics(o[None])  # quantised once (§0) for the three metrics
            values = {k: float(fn(levels)[0]) for k, fn in metrics.items()}
            if reference is not None and reference.shape == o.shape:
                # Full-reference metrics on the 8-bit images a user would save and compare.
                o8, r8 = (torch.round(v.clamp(0, 1) * 255) / 255 for v in (o[None], reference[None]))
                values["PSNR"] = float(peak_signal_noise_ratio(o8, r8, data_range=1.0))
                values["SSIM"] = float(structural_similarity_index_measure(o8, r8, data_range=1.0))
                values["CIEDE2000"] = ciede2000(o8[0], r8[0])
                # how colourful and contrasty against the reference (1: alike; a restorer
                # that hedges towards grey and flat scores below 1)
                own, ref = (lab_statistics(kornia.color.rgb_to_lab(v))[0] for v in (o8, r8))
                # undefined (NaN) for a grey or flat reference: mean chroma or L* spread under
                # 0.5 CIELab units, below what the eye tells from none (a ratio to ~0 is noise)
                ratio = torch.where(ref > 0.5, own / ref, torch.nan)
                values["chroma_vs_reference"], values["contrast_vs_reference"] = float(ratio[0]), float(ratio[1])
            row["methods"][m] = values
        rows.append(row)
        if cfg.get("grids") is not None and reference is not None:
            keep.append((f.stem, x, outputs, reference))
    means = {}
    for m in rows[0]["methods"] if rows else []:
        keys = {k for r in rows if m in r["methods"] for k in r["methods"][m]}
        means[m] = {k: float(np.nanmean([r["methods"][m][k] for r in rows if m in r["methods"] and k in r["methods"][m]]))
                    for k in sorted(keys)}
    result = {"resolution": "native" if cfg["eval_size"] is None else f"{cfg['eval_size']}x{cfg['eval_size']} (bicubic)",
              "canny": cfg.get("canny", "octave"), "images": rows, "mean": means, "failed": failed,
              "scenes": per_scene(rows), "gain_vs_input": gain_vs_input(rows)}
    if keep:
        result["grids"] = write_real_grids(keep, rows, cfg, Path(cfg["grids"]))
    return result


#: A pair counts as a good input when the untouched photograph already scores this PSNR (dB)
#: against its reference.
GOOD_INPUT_DB = 20.0


def _gains(gains: list[float]) -> dict:
    g = np.asarray(gains, dtype=np.float64)
    if not g.size:
        return {"n": 0}
    worst = np.sort(g)[: max(1, int(np.ceil(g.size / 10)))]
    return {"n": int(g.size), "mean_gain_db": float(g.mean()), "below_input_share": float((g < 0).mean()),
            "p10_gain_db": float(np.percentile(g, 10)), "worst_tenth_mean_gain_db": float(worst.mean()),
            "worst_gain_db": float(g.min())}


def gain_vs_input(rows: list[dict], good_db: float = GOOD_INPUT_DB) -> dict:
    """Per method, its PSNR gain over the untouched input on each pair with a reference: the
    mean, the share below the input, the 10th percentile, the mean of the worst tenth and the
    worst; over all pairs and over the good inputs (the input already at >= ``good_db`` dB),
    where a restorer should do no harm."""
    out = {}
    scored = [r for r in rows if "PSNR" in r["methods"].get("input", {})]
    methods = [m for m in (scored[0]["methods"] if scored else {}) if m != "input"]
    for m in methods:
        pairs = [(r["methods"]["input"]["PSNR"], r["methods"][m]["PSNR"]) for r in scored if "PSNR" in r["methods"].get(m, {})]
        pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
        out[m] = {"all": _gains([b - a for a, b in pairs]),
                  "good_inputs": _gains([b - a for a, b in pairs if a >= good_db]), "good_input_db": good_db}
    return out


def per_scene(rows: list[dict]) -> dict:
    """Per scene and method: mean of each full-reference metric; and across scenes, the
    mean and spread (min, max) of the per-scene means, so that a long clip of one scene
    does not pass for many independent photographs."""
    by_scene: dict[str, list[dict]] = {}
    for r in rows:
        if "PSNR" in r["methods"].get("input", {}):  # photographs with a reference only
            by_scene.setdefault(r.get("scene", r["file"]), []).append(r)
    table = {}
    for scene, rs in sorted(by_scene.items()):
        table[scene] = {"n": len(rs), "methods": {}}
        for m in rs[0]["methods"]:
            vals = {k: float(np.mean([r["methods"][m][k] for r in rs if k in r["methods"].get(m, {})]))
                    for k in ("PSNR", "SSIM", "CIEDE2000") if k in rs[0]["methods"][m]}
            table[scene]["methods"][m] = vals
    spread = {}
    methods = next(iter(table.values()))["methods"] if table else {}
    for m in methods:
        spread[m] = {}
        for k in methods[m]:
            v = [t["methods"][m][k] for t in table.values() if k in t["methods"].get(m, {})]
            spread[m][k] = {"mean_of_scenes": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v))}
    return {"per_scene": table, "across_scenes": spread}


GRID_METHODS = ("input", "gray_world", "clahe", "udcp", "model")


def write_real_grids(keep, rows, cfg: dict, out_dir: Path) -> list[str]:
    """Grids input | gray world | CLAHE | UDCP | model | reference, one row per photograph,
    each tile labelled with the method and its PSNR / CIEDE2000 against the reference.
    ``real.grid_files``: the stems to show; by default the best, median and worst pairs by
    the model's PSNR gain over the input (or by the input's PSNR without a model)."""
    by_stem = {k[0]: k for k in keep}
    scores = {r["file"].rsplit(".", 1)[0]: r["methods"] for r in rows}
    chosen = list(cfg.get("grid_files") or [])
    if not chosen:
        key = (lambda s: scores[s]["model"]["PSNR"] - scores[s]["input"]["PSNR"]) if "model" in next(iter(scores.values())) \
            else (lambda s: scores[s]["input"]["PSNR"])
        order = sorted(by_stem, key=key)
        n = len(order)
        chosen = list(dict.fromkeys([order[-1], order[-2 if n > 1 else -1], order[n // 2], order[1 if n > 1 else 0], order[0]]))
    size = int(cfg.get("grid_tile") or 256)
    strips = []
    for stem in chosen:
        if stem not in by_stem:
            raise InputFileError(stem, "real.grid_files names a photograph without a reference in real.input")
        _, x, outputs, ref = by_stem[stem]
        h, w = x.shape[-2:]
        th, tw = size, max(1, round(w * size / h))
        tiles = []
        for m in [m for m in GRID_METHODS if m in outputs] + ["reference"]:
            img = ref if m == "reference" else outputs[m]
            img = F.interpolate(img[None], (th, tw), mode="bilinear", antialias=True, align_corners=False)[0].clamp(0, 1)
            v = scores[stem].get(m, {})
            text = f"{stem.replace('_input', '')} input" if m == "input" else m
            if "PSNR" in v:
                text += f" {v['PSNR']:.1f} dB dE {v['CIEDE2000']:.1f}"
            tiles.append(label_tile(img, text))
        strips.append(torch.cat(tiles, 2))
    width = max(s.shape[-1] for s in strips)
    strips = [F.pad(s, (0, width - s.shape[-1])) for s in strips]
    path = out_dir / "real_pairs_grid.png"
    write_image(path, (torch.cat(strips, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    return [str(path), *chosen]


def write_report(results: dict, out_dir: Path) -> None:
    model = f"`{results['ckpt_path']}`" if results["ckpt_path"] else "none (ckpt_path=none): input and baselines only"
    lines = ["# RUIG evaluation report", "", f"Model: {model}; seed {results['seed']}.", ""]
    syn = results.get("synthetic")
    if syn:
        methods = list(next(iter(syn.values())))
        lines += ["## Synthetic benchmark (PSNR dB / SSIM per water type)", "",
                  "Held-out scenes rendered physics-only with 8-bit output at the configured vertical depths; "
                  "`oracle` inverts the model with the true optics and ranges.", "",
                  "| water | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
        for w, d in syn.items():
            lines.append(f"| {w} | " + " | ".join(f"{d[m]['psnr']:.2f} / {d[m]['ssim']:.3f}" for m in methods) + " |")
        lines += ["", "![per type](synthetic_psnr_per_type.png)", "", "![grid](synthetic_grid.png)", ""]
    real = results.get("real")
    if real:
        metric_names = sorted({k for m in real["mean"].values() for k in m})
        lines += [f"## Real photographs (means over {len(real['images'])} images, evaluated at {real['resolution']})", "",
                  f"Conventions: UCIQE `matlab`, UIQM `paper`, CCF `matlab` "
                  f"({ {'octave': 'Octave', 'matlab': 'MATLAB'}[real.get('canny', 'octave')]} Canny); "
                  "see the Metrics section of the README.", "",
                  "| method | " + " | ".join(metric_names) + " |", "|---|" + "---|" * len(metric_names)]
        for m, vals in real["mean"].items():
            lines.append(f"| {m} | " + " | ".join(f"{vals[k]:.4f}" if k in vals and not math.isnan(vals[k]) else "-"
                                                   for k in metric_names) + " |")
        n_ref = sum(1 for r in real["images"] if "PSNR" in r["methods"].get("input", {}))
        if n_ref:
            lines += ["", f"PSNR, SSIM and CIEDE2000 are against the `*_reference` images, on the {n_ref} inputs "
                          "that have one (8-bit levels of both; CIEDE2000 is the mean per-pixel difference, lower is better)."]
            spread = real["scenes"]["across_scenes"]  # scenes with references only
            n_scenes = len(real["scenes"]["per_scene"])
            lines += ["", f"Per scene ({n_scenes} scenes): mean of the per-scene means [worst scene, best scene]", "",
                      "| method | PSNR | SSIM | CIEDE2000 |", "|---|---|---|---|"]
            for m, d in spread.items():
                cells = []
                for k in ("PSNR", "SSIM", "CIEDE2000"):
                    if k in d:
                        lo, hi = (d[k]["max"], d[k]["min"]) if k == "CIEDE2000" else (d[k]["min"], d[k]["max"])
                        cells.append(f"{d[k]['mean_of_scenes']:.3f} [{lo:.3f}, {hi:.3f}]")
                    else:
                        cells.append("-")
                lines.append(f"| {m} | " + " | ".join(cells) + " |")
            gains = real.get("gain_vs_input", {})
            if gains:
                lines += ["", f"PSNR gain over the input, all pairs and the good inputs (input >= {GOOD_INPUT_DB:g} dB)", "",
                          "| method | all: mean / below input / 10th pct (dB) | good inputs: n / mean / below input |",
                          "|---|---|---|"]
                for m, d in gains.items():
                    a, g = d["all"], d["good_inputs"]
                    cell_a = f"{a['mean_gain_db']:.2f} / {a['below_input_share']:.0%} / {a['p10_gain_db']:.2f}" if a["n"] else "-"
                    cell_g = (f"{g['n']} / {g['mean_gain_db']:.2f} / {g['below_input_share']:.0%}" if g["n"] else "0")
                    lines.append(f"| {m} | {cell_a} | {cell_g} |")
        if real.get("grids"):
            rel = Path(real["grids"][0]).name
            lines += ["", f"![real pairs]({rel})", "", "Rows: " + ", ".join(real["grids"][1:])]
        if real["failed"]:
            lines += ["", "Skipped: " + "; ".join(real["failed"])]
    strict, undefined = strict_json(results)
    if undefined:
        lines += ["", f"`null` in results.json ({undefined} values): undefined (NaN, or an infinity such as the "
                      "PSNR of identical images); `-` in the tables above."]
    write_text_atomic(out_dir / "report.md", "\n".join(lines) + "\n")
    write_text_atomic(out_dir / "results.json", json.dumps(strict, indent=1, allow_nan=False))


def strict_json(value) -> tuple[object, int]:
    """``value`` with every NaN and infinity replaced by ``None`` (JSON ``null``), so that
    results.json is valid JSON for strict readers (which reject ``NaN`` and ``Infinity``);
    and how many were replaced."""
    if isinstance(value, float):
        return (value, 0) if math.isfinite(value) else (None, 1)
    if isinstance(value, (dict, list, tuple)):
        items = value.items() if isinstance(value, dict) else enumerate(value)
        pairs = [(k, strict_json(v)) for k, v in items]
        n = sum(c for _, (_, c) in pairs)
        return ({k: v for k, (v, _) in pairs} if isinstance(value, dict) else [v for _, (v, _) in pairs]), n
    return value, 0


#: ``ckpt_path`` that scores no model, only the input and the baselines.
NO_MODEL = "none"


def model_to_score(ckpt_path: str | None):
    """(model, what the report names): the shipped restorer for ``None`` (as ``ruig-restore``),
    no model for ``"none"``, else the checkpoint or weights file named."""
    from ruig.lit.checkpoint import load_restorer, shipped_weights

    if ckpt_path is None:
        return load_restorer(None), f"shipped restorer ({shipped_weights()})"
    if str(ckpt_path).strip().lower() == NO_MODEL:
        return None, None
    return load_restorer(ckpt_path), str(ckpt_path)


def evaluate(cfg: dict) -> dict:
    from ruig.optics.report import parse_water_types

    nr_metrics(cfg["real"].get("canny", "octave"))  # a bad variant fails before any work
    torch.manual_seed(cfg["seed"])
    model, ckpt = model_to_score(cfg["ckpt_path"])
    out_dir = Path(cfg["output_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {"ckpt_path": ckpt, "seed": cfg["seed"]}
    syn = dict(cfg["synthetic"])
    if syn["enabled"]:
        syn["water_types"] = list(parse_water_types(syn["water_types"]))
        syn["seed"] = cfg["seed"]
        results["synthetic"] = synthetic_benchmark(model, syn, cfg["baselines"], out_dir)
    if cfg["real"]["input"]:
        results["real"] = real_benchmark(model, dict(cfg["real"]), cfg["baselines"])
    write_report(results, out_dir)
    return results
