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
    enabled: bool = True
    source: str = "embedded"
    source_kwargs: dict = field(default_factory=dict)
    water_types: Any = "all"
    depths_m: list = field(default_factory=lambda: [2.0, 5.0, 10.0])
    crop_size: int = 224
    optical_depth: Optional[float] = 1.0


@dataclass
class RealConfig:
    input: Optional[str] = None
    eval_size: Optional[int] = 256
    limit: Optional[int] = None
    methods: dict = field(default_factory=dict)
    canny: str = "octave"
    no_reference_metrics: bool = True
    scenes: Optional[str] = None
    grids: Optional[str] = None
    grid_files: list = field(default_factory=list)
    grid_tile: int = 256


@dataclass
class EvaluateConfig:
    ckpt_path: Optional[str] = None
    output_dir: str = "evaluation"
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
