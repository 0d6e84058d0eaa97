"""docs/extending.md's worked example, applied as written to a copy of the package: the three
files it names change, a training config takes the new key, and the sampler, render and kernel
tests pass on the copy."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, SHARED

DOC = REPO / "docs" / "extending.md"

#: Where each snippet of the worked example goes, in the doc's order: (file, anchor line,
#: how). "after": the snippet goes after the one line holding the anchor; "replace": it
#: replaces that line.
PLACES = [("ruig/data/sampling.py", "forward_scatter_px_per_m: tuple[float, float]", "after"),
          ("ruig/data/sampling.py", '"forward_scatter_px_per_m": self._uniform(', "after"),
          ("ruig/render/functional.py", "forward_scatter_px_per_m: torch.Tensor | None = _values(optional=True)", "after"),
          ("ruig/render/functional.py", "    return linear + sigma * noise", "replace"),
          ("ruig/render/functional.py", "x = sensor_noise(x, params.noise_shot.to(dev)", "replace")]


def worked_example() -> list[str]:
    """The code blocks of the doc's worked example, in order."""
    text = DOC.read_text()
    section = text[text.index("## Worked example"):text.index("**What the kernel does meanwhile.**")]
    return [m.group(1) for m in re.finditer(r"```(?:python|yaml)\n(.*?)```", section, re.S)]


def apply_example(root: Path) -> set[str]:
    """Apply the worked example to the copy at ``root``; returns the files it changed."""
    blocks = worked_example()
    assert len(blocks) == len(PLACES), f"{DOC.name}: {len(blocks)} snippets, this test places {len(PLACES)}"
    changed = set()
    for block, (name, anchor, how) in zip(blocks, PLACES):
        path = root / name
        lines = path.read_text().splitlines(keepends=True)
        hits = [i for i, line in enumerate(lines) if anchor in line]
        assert len(hits) == 1, f"{name}: the anchor {anchor!r} of a snippet of {DOC.name} is found {len(hits)} times"
        i = hits[0]
        lines[i:i + 1] = [lines[i], block] if how == "after" else [block]
        path.write_text("".join(lines))
        changed.add(name)
    # the signature change the doc states in words: a keyword argument row=None
    fn = root / "ruig/render/functional.py"
    text = fn.read_text()
    sig = "shared: torch.Tensor | None = None) -> torch.Tensor:"
    assert text.count(sig) == 1, "sensor_noise's signature is not the one docs/extending.md describes"
    fn.write_text(text.replace(sig, "shared: torch.Tensor | None = None, row=None) -> torch.Tensor:"))
    return changed


CHECK = r'''
import warnings, torch
from ruig.data import ParameterSampler, SamplerConfig
from ruig.render import RenderParams, Stages, render
from ruig.render import pipeline
off = ParameterSampler().sample(0, 0, 3, 2.0)
assert "noise_row" not in off, "an optional parameter that is off was emitted"
cfg = SamplerConfig(noise_row=(0.001, 0.002))
on = [ParameterSampler(cfg).sample(0, 0, i, 2.0) for i in range(2)]
assert all(0.001 <= p["noise_row"] <= 0.002 for p in on)
assert {k: v for k, v in on[0].items() if k != "noise_row"} == ParameterSampler().sample(0, 0, 0, 2.0)
clean = torch.randint(96, 160, (2, 3, 24, 40), dtype=torch.uint8, generator=torch.Generator().manual_seed(1))
rng = torch.full((2, 24, 40), 2.0)  # mid-grey scenes at 2 m: nothing is clipped at 0 or 1
with warnings.catch_warnings():
    warnings.simplefilter("error")  # no fallback warning: the kernel renders the run that leaves it off
    render(clean, rng, RenderParams.collate([ParameterSampler().sample(0, 0, i, 2.0) for i in range(2)]))
linear = Stages(decode_srgb=False, exposure=False, white_balance=False, quantize=False)
with_rows = render(clean.float() / 255, rng, RenderParams.collate(on), linear, backend="torch")
without = render(clean.float() / 255, rng, RenderParams.collate([{**p, "noise_row": 0.0} for p in on]), linear,
                 backend="torch")
d = with_rows - without
assert float(d.std(dim=-1).max()) < 1e-6 and float(d.mean(dim=-1).std()) > 1e-4, "not one offset per row"
# the config group has the key without a line of YAML: a training config sets it
from hydra import compose, initialize_config_module
from ruig.lit.train import sampler_config
with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
    train = compose("train", overrides=["experiment=restorer", "physics.noise_row=[0,0.002]"])
    plain = compose("train", overrides=["physics=ocean"])
assert sampler_config(train.physics).noise_row == (0.0, 0.002)
assert list(plain.physics.noise_row) == [0.0, 0.0]
print("ok")
'''


@pytest.mark.slow
def test_the_worked_example_of_extending_md_works_as_written(tmp_path):
    root = tmp_path / "copy"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for part in ("ruig", "tests", "conf", "scripts", "benchmarks", "pyproject.toml", "setup.py"):
        src = REPO / part
        if src.is_dir():
            shutil.copytree(src, root / part, ignore=ignore, symlinks=True)
        elif src.is_file():
            shutil.copy2(src, root / part)
    changed = apply_example(root)
    assert changed == {"ruig/data/sampling.py", "ruig/render/functional.py"}
    shutil.rmtree(root / "ruig" / "conf", ignore_errors=True)
    shutil.copytree(root / "conf", root / "ruig" / "conf")  # pkg://ruig.conf, as the wheel ships it
    env = {**os.environ, "PYTHONPATH": str(root), "RUIG_SHARED": str(SHARED)}
    res = subprocess.run([sys.executable, "-c", CHECK], cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-3000:]
    res = subprocess.run([sys.executable, "-c", "import ruig; print(ruig.__file__)"], cwd=root, env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.stdout.strip() == str(root / "ruig" / "__init__.py")  # the copy is what the tests import
    # the tests of the parts it touched, on the copy, unchanged
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-m", "not slow",
                          "tests/test_render_kernel.py", "tests/test_data.py", "tests/test_render.py"],
                         cwd=root, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
