"""Cluster use: a real sweep through submitit's local executor (the engine behind
hydra=submitit_slurm), and ruig-generate split into shards that do not overlap."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

BIN = Path(sys.executable).parent


def test_the_slurm_launcher_config_composes_to_submitit():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install 'ruig[cluster]'")
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        cfg = compose("train", overrides=["hydra=submitit_slurm", "trainer=ddp", "trainer.devices=4"],
                      return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert launcher.tasks_per_node == 4 and launcher.gpus_per_node == 4 and launcher.nodes == 1


@pytest.mark.slow
def test_a_two_job_sweep_through_submitit_local(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install 'ruig[cluster]'")
    sweep = tmp_path / "sweep"
    res = subprocess.run([str(BIN / "ruig-train"), "-m", "hydra=submitit_local", "experiment=smoke",
                          "model.losses.l1=10,100", "train_steps=2", "callbacks.progress_bar=null",
                          f"hydra.sweep.dir={sweep}"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert len(jobs) == 2 and all(p.name.startswith(f"{i}_") and f"model.losses.l1={w}," in p.name
                                  for i, (p, w) in enumerate(zip(jobs, (10, 100))))
    for job, weight in zip(jobs, (10.0, 100.0)):
        assert (job / "checkpoints" / "last.ckpt").is_file()
        assert json.loads((job / "metrics.json").read_text())["batches_trained"] == 2
        assert f"l1: {weight:g}\n" in (job / ".hydra" / "config.yaml").read_text()
    logs = list((sweep / ".submitit").rglob("*_log.out"))
    assert len(logs) == 2  # each job ran as a submitit job, with its own log


@pytest.mark.slow
def test_generate_shards_do_not_overlap_and_a_plain_run_merges_them(tmp_path):
    out = tmp_path / "set"
    args = [str(BIN / "ruig-generate"), "limit=5", "water_types=[I]", "depths_m=[2]", "num_workers=1",
            f"output_dir={out}"]
    procs = [subprocess.Popen([*args, f"shard=[{k},2]"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k in (0, 1)]  # two jobs at once, as a cluster array runs them
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
    shards = [[json.loads(x) for x in (out / f"manifest.shard{k}of2.jsonl").read_text().splitlines()] for k in (0, 1)]
    assert [sorted(r["source_index"] for r in rows) for rows in shards] == [[0, 2, 4], [1, 3]]
    assert not (out / "manifest.jsonl").exists()
    again = subprocess.run([*args, "shard=[1,2]"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "0 rendered now" in again.stdout  # a shard resumes its own part
    merged = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert merged.returncode == 0 and "5 images listed" in merged.stdout and "0 rendered now" in merged.stdout
    rows = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert sorted(r["source_index"] for r in rows) == [0, 1, 2, 3, 4]
    assert sorted(p.name for p in out.glob("*.jsonl")) == ["manifest.jsonl"]  # the shards' manifests merged
    bad = subprocess.run([*args, "shard=[2,2]"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "shard must be [k, n] with 0 <= k < n" in bad.stderr.strip().splitlines()[-1]
