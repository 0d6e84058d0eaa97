"""Samples/s of the training DataLoader over several short epochs: workers started afresh
every epoch (the epoch set on the dataset in the main process, as before) against persistent
workers fed (epoch, index) by :class:`ruig.data.dataset.EpochSampler`. Prints JSON.

    python scripts/bench_loader.py [--epochs 6] [--length 64] [--workers 2] [--source mix|embedded]

The samples are the same in both (checked); only the worker start-up differs. ``mix`` reads
the photographs and RGB-D folders of ``RUIG_SHARED/data`` (default ``../shared/data``);
without them, or with ``--source embedded``, the embedded scenes are used.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.data.splits import make_sources  # noqa: E402
from ruig.data.dataset import Augment, EpochSampler, UnderwaterDataset, collate, worker_init_fn  # noqa: E402
from ruig.native import cpu_name  # noqa: E402

SHARED = Path(os.environ.get("RUIG_SHARED", Path(__file__).resolve().parents[2] / "shared"))


def sources(kind: str):
    data = SHARED / "data"
    if kind == "mix" and (data / "inair_kodak").is_dir():
        return make_sources("mix", photo_dirs=[data / "inair_kodak", data / "inair_bsds"],
                            rgbd_dirs=[data / "rgbd", data / "rgbd_slambook"])[0], "mix"
    return make_sources("embedded", n_train=16, scene_height=240, scene_width=320)[0], "embedded"


def run(ds, epochs: int, workers: int, batch: int, persistent: bool) -> tuple[float, list]:
    """Seconds for ``epochs`` epochs and the (epoch, index) of every sample drawn. Fresh
    workers: a loader per epoch over plain indices (the epoch set on the dataset first, as
    before); persistent: one loader over EpochSampler's (epoch, index)."""
    sampler = EpochSampler(len(ds), seed=0)
    kw = dict(batch_size=batch, num_workers=workers, collate_fn=collate, worker_init_fn=worker_init_fn, drop_last=True)
    kept = DataLoader(ds, sampler=sampler, persistent_workers=True, **kw)
    seen, start = [], time.perf_counter()
    for epoch in range(epochs):
        sampler.set_epoch(epoch)
        ds.set_epoch(epoch)
        loader = kept if persistent else DataLoader(ds, sampler=[i for _, i in sampler], **kw)
        for b in loader:
            seen.append([(p["epoch"], p["index"]) for p in b["params"]])
    return time.perf_counter() - start, seen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--length", type=int, default=64, help="samples per epoch")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--source", default="mix", choices=("mix", "embedded"))
    args = ap.parse_args()
    train, kind = sources(args.source)
    ds = UnderwaterDataset(train, augment=Augment(144, 128, True), length=args.length)
    n = args.epochs * (args.length // args.batch) * args.batch
    fresh_s, fresh = run(ds, args.epochs, args.workers, args.batch, persistent=False)
    kept_s, kept = run(ds, args.epochs, args.workers, args.batch, persistent=True)
    if fresh != kept:
        raise SystemExit("bench_loader: the two loaders drew different samples")
    print(json.dumps({
        "cpu": cpu_name(), "cores": os.cpu_count(), "source": kind, "epochs": args.epochs,
        "samples_per_epoch": args.length, "workers": args.workers, "batch": args.batch,
        "samples_per_s_fresh_workers_each_epoch": round(n / fresh_s, 1),
        "samples_per_s_persistent_workers": round(n / kept_s, 1),
        "speedup": round(fresh_s / kept_s, 2),
    }, indent=1))


if __name__ == "__main__":
    main()
