"""``ruig-evaluate``: synthetic benchmark per water type and the real-photograph table."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from ruig.cli.app import CONFIG_PATH, exit_if_failed, report_user_errors


@dataclass
class SyntheticConfig:
    """The synthetic benchmark: held-out scenes rendered per water type and depth."""

    enabled: bool = True
    source: str = "embedded"  # embedded (held-out test scenes) | nyu (official test split)
    source_kwargs: dict = field(default_factory=lambda: {"n_test": 8, "scene_height": 240, "scene_width": 320})
    water_types: Any = "all"
    depths_m: list = field(default_factory=lambda: [2.0, 5.0, 10.0])
    crop_size: int = 224
    optical_depth: Optional[float] = 1.0  # median c(550) * range of each scene; null = unscaled depth


@dataclass
class RealConfig:
    """Real photographs: full-reference metrics where a reference exists, no-reference ones."""

    input: Optional[str] = None        # folder of real underwater photographs
    eval_size: Optional[int] = 256     # metrics and restoration at this square size (bicubic); null = native
    limit: Optional[int] = None        # at most this many photographs
    methods: dict = field(default_factory=dict)  # other methods' outputs, +real.methods.NAME=FOLDER; matched by stem
    canny: str = "octave"              # Canny inside CCF's CONI: octave (validated) | matlab (§3.3.a)
    no_reference_metrics: bool = True  # UCIQE, UIQM and CCF too (false: full-reference metrics only)
    scenes: Optional[str] = None       # CSV `name,scene`: photographs of one scene (benchmarks/lsui_scenes.csv)
    grids: Optional[str] = "${output_dir}"  # folder for real_pairs_grid.png (null: none)
    grid_files: list = field(default_factory=list)  # stems to show; [] = best, median and worst by PSNR gain
    grid_tile: int = 256               # tile height (pixels) in the grids


@dataclass
class EvaluateConfig:
    """The settings of ``ruig-evaluate`` and their defaults (``conf/evaluate.yaml`` sets only
    Hydra's own)."""

    ckpt_path: Optional[str] = None  # null: the shipped restorer (as ruig-restore); none: input and baselines only
    output_dir: str = "evaluation"   # report.md, results.json and figures go here
    seed: int = 0
    baselines: list = field(default_factory=lambda: ["gray_world", "clahe", "udcp"])
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)
    real: RealConfig = field(default_factory=RealConfig)


ConfigStore.instance().store(name="evaluate_schema", node=EvaluateConfig)


@report_user_errors("ruig-evaluate", required=("output_dir",))
def run(cfg) -> dict:
    from ruig.evaluate import evaluate

    results = evaluate(OmegaConf.to_container(cfg, resolve=True))
    print(f"wrote {cfg.output_dir}/report.md and results.json")
    exit_if_failed("ruig-evaluate", (results.get("real") or {}).get("failed", []), "photograph(s)")
    return results


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="evaluate")
def main(cfg) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
