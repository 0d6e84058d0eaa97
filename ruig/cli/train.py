"""``ruig-train``: a thin Hydra app around :func:`ruig.lit.train.train`."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from ruig.cli.app import CONFIG_PATH, report_user_errors


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="train")
def main(cfg: DictConfig) -> float | None:
    from ruig.lit.train import train

    return report_user_errors("ruig-train")(train)(cfg)


if __name__ == "__main__":
    main()
