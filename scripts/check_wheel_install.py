"""Build RUIG's wheel, install it (no editable links) into a throwaway folder and run
``ruig-optics`` from there, to prove the Hydra configs (every YAML of ``conf/``), the C sources of the render and
metric kernels and their libraries (built with the wheel) ship inside the package.

Prints JSON: {"wheel": ..., "package_dir": ..., "configs_found": true, "configs_missing": [], "rc": 0,
"kernels_load": true, "weights_found": true}. Exit status is non-zero if anything fails. Dependencies come
from the running interpreter's environment.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="ruig-wheel-") as tmp:
        tmp = Path(tmp)
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(tmp / "dist"), str(REPO)], check=True)
        wheel = next((tmp / "dist").glob("ruig-*.whl"))
        site = tmp / "site"
        subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                       check=True)
        env = dict(os.environ, PYTHONPATH=str(site))
        where = subprocess.run([sys.executable, "-c", "import ruig, sys; print(ruig.__file__)"], cwd=tmp,
                               env=env, capture_output=True, text=True, check=True).stdout.strip()
        run = subprocess.run([sys.executable, "-m", "ruig.cli.optics", "water_types=I", f"output_dir={tmp / 'out'}"],
                             cwd=tmp, env=env, capture_output=True, text=True)
        # every YAML of conf/ (every config group) is in the installed package
        missing = sorted(str(f.relative_to(REPO / "conf")) for f in (REPO / "conf").rglob("*.yaml")
                         if not (site / "ruig" / "conf" / f.relative_to(REPO / "conf")).is_file())
        ok = run.returncode == 0 and (tmp / "out" / "wideband.csv").is_file() and where.startswith(str(site)) \
            and not missing
        # the C kernels' sources and the libraries built from them ship in the wheel, and load from there
        kernel = subprocess.run([sys.executable, "-W", "error", "-c", "from ruig.render.kernel import kernel as a; "
                                 "from ruig.metrics.kernel import kernel as b; from ruig.nn.affine_kernel import kernel as c; "
                                 "print(a().path); print(b().path); print(c().path)"],
                                cwd=tmp, env=env, capture_output=True, text=True)
        kernel_ok = kernel.returncode == 0 and all(line.startswith(str(site)) for line in kernel.stdout.split())
        # the shipped restorer's weights and model card are package data too
        weights = subprocess.run([sys.executable, "-c", "from ruig.lit.checkpoint import shipped_weights as w; p = w(); "
                                  "print(p.stat().st_size, (p.parent / 'MODEL_CARD.md').is_file())"],
                                 cwd=tmp, env=env, capture_output=True, text=True)
        weights_ok = weights.returncode == 0 and weights.stdout.split()[1:] == ["True"] \
            and int(weights.stdout.split()[0]) > 1_000_000
        print(json.dumps({"wheel": wheel.name, "package_dir": where, "configs_found": ok, "configs_missing": missing,
                          "rc": run.returncode,
                          "kernels_load": kernel_ok, "weights_found": weights_ok,
                          "stderr": (run.stderr + kernel.stderr + weights.stderr)[-500:]}))
        return 0 if ok and kernel_ok and weights_ok else 1


if __name__ == "__main__":
    sys.exit(main())
