"""``ruig-optics``: print and save the wideband coefficient table, optionally the figure."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore

from ruig.cli.app import CONFIG_PATH, report_user_errors
from ruig.optics.report import format_table, parse_water_types, plot_figure3, wideband_table, write_csv


@dataclass
class OpticsConfig:
    """The settings of ``ruig-optics`` and their defaults (``conf/optics.yaml`` sets only
    Hydra's own)."""

    water_types: Any = "all"      # all | ocean | coastal | one type | a list such as [I,III,9C]
    depth_m: float = 5.0          # vertical depth of the scene below the surface (m)
    range_m: float = 5.0          # camera-object range along the line of sight (m)
    camera: str = "nikon_d90"     # nikon_d90 | canon_5d_mark_ii | nikon_d5100 | nikon_5100_npl
    kd_source: str = "jerlov1976"  # jerlov1976 | austin_petzold1986
    plot: bool = False            # also write the Figure-3 style PNG
    output_dir: str = "outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}"
    csv_name: str = "wideband.csv"

ConfigStore.instance().store(name="optics_schema", node=OpticsConfig)


@report_user_errors("ruig-optics", required=("output_dir",))
def run(cfg: OpticsConfig) -> list[dict]:
    waters = parse_water_types(cfg.water_types)
    rows = wideband_table(waters, cfg.depth_m, cfg.range_m, cfg.camera, cfg.kd_source)
    out = Path(cfg.output_dir)
    print(format_table(rows))
    csv_path = write_csv(rows, out / cfg.csv_name)
    print(f"wrote {csv_path}")
    if cfg.plot:
        png = plot_figure3(out / "figure3_beta_d.png", cfg.depth_m, cfg.range_m, cfg.camera, cfg.kd_source)
        print(f"wrote {png}")
    return rows


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="optics")
def main(cfg: OpticsConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
