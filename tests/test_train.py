"""Configs compose and instantiate; smoke training; resume; checkpoints; DDP; multirun; errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from ruig.lit import load_restorer
from ruig.lit.train import build, train

EXE = str(Path(sys.executable).parent / "ruig-train")
CONF = Path(__file__).resolve().parents[1] / "conf"


def cfg_for(tmp_path, *overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        return compose("train", overrides=[f"paths.output_dir={tmp_path}", *overrides])


def options(group):
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


#: Options that read the third-party data beside the repository (RUIG_SHARED).
NEEDS_SHARED = {("data", "nyu"), ("data", "folder"), ("data", "mix"), ("experiment", "paper"),
                ("experiment", "restorer")}


@pytest.mark.slow
@pytest.mark.parametrize("group,option", [(g, o) for g in ("data", "physics", "model", "trainer", "callbacks",
                                                          "logger", "experiment", "debug") for o in options(g)])
def test_every_option_composes_and_instantiates(tmp_path, request, group, option):
    extra = []
    if (group, option) in NEEDS_SHARED:  # the others build from the repository alone
        rgbd = request.getfixturevalue("shared_dir") / "data" / "rgbd"
        if (group, option) in (("data", "nyu"), ("experiment", "paper")):
            extra = [f"data.source_kwargs.path={rgbd / 'nyu_depth_v2_labeled_TINY_CONSTRUCTED.mat'}"]
        if (group, option) == ("data", "folder"):
            extra = [f"data.source_kwargs.path={rgbd}"]
    if option == "tensorboard":  # optional dependency, not installed by make test: compose only
        cfg = cfg_for(tmp_path, f"{group}={option}")
        assert cfg.logger.tensorboard._target_.endswith("TensorBoardLogger")
        return
    if group == "trainer" and option == "gpu":
        cfg = cfg_for(tmp_path, f"{group}={option}")
        assert cfg.trainer.accelerator == "gpu"  # no GPU here: compose only
        return
    cfg = cfg_for(tmp_path, f"{group}={option}", *extra)
    if group == "trainer" and option == "ddp":
        assert cfg.trainer.strategy.startswith("ddp") and cfg.trainer.devices == 2
        return
    dm, model, trainer = build(cfg)
    dm.setup()
    affine = cfg.model.net._target_ == "ruig.nn.AffineRestorer"
    assert len(dm.train_set) > 0 and model.downsample_factor == (1 if affine else 2 ** cfg.model.net.num_downs)


@pytest.mark.slow
def test_smoke_fit_writes_checkpoint_and_finite_losses(tmp_path):
    cfg = cfg_for(tmp_path, "experiment=smoke", "callbacks.progress_bar=null")
    value = train(cfg)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["global_step"] == 12 and metrics["batches_trained"] == 6
    for k in ("train/loss_d", "train/loss_g", "train/loss_l1"):
        assert torch.isfinite(torch.tensor(metrics[k]))
    assert value == pytest.approx(metrics["val/psnr"]) and 0 < value < 60
    assert (tmp_path / "checkpoints" / "last.ckpt").is_file()
    assert list((tmp_path / "csv").rglob("val_samples/*.png"))
    ledger = (tmp_path / "ledger" / "train_rank0.jsonl").read_text().splitlines()
    assert len(ledger) == 12 and {"water", "depth_m", "noise_seed"} <= set(json.loads(ledger[0]))
    assert [json.loads(x)["epoch"] for x in ledger] == [0] * 4 + [1] * 4 + [2] * 4


@pytest.mark.slow
def test_checkpoint_round_trip(tmp_path):
    cfg = cfg_for(tmp_path, "experiment=smoke", "train_steps=2", "callbacks.progress_bar=null")
    train(cfg)
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    raw = torch.load(ckpt, weights_only=True)
    assert raw["ruig_kind"] == "ruig.Restorer" and raw["hyper_parameters"]["net"] == {
        "_target_": "ruig.nn.UNetGenerator", "num_downs": 6, "ngf": 8, "norm": "batch", "dropout": 0.5}
    model = load_restorer(ckpt)
    assert not model.training
    twin = load_restorer(ckpt)
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(model(x), twin(x))


@pytest.mark.slow
def test_resume_after_sigkill_reaches_the_same_step(tmp_path):
    # The run kills itself with SIGKILL at global step 10 (tests/train_hooks.py), two steps
    # after the checkpoint of step 8: no polling, so the outcome does not depend on the
    # machine's speed. The resumed run must end where an uninterrupted one ends.
    run_dir = tmp_path / "run"
    args = [EXE, "experiment=smoke", "train_steps=12", "callbacks.model_checkpoint.every_n_train_steps=4",
            "callbacks.progress_bar=null", f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
    killed = subprocess.run([*args, "+callbacks.kill={_target_:train_hooks.SigkillAt,global_step:10}"], env=env,
                            capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    last = run_dir / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 8 and not (run_dir / "metrics.json").exists()
    # resumed in this process (the same config; the killed run was the real program)
    train(cfg_for(run_dir, *[a for a in args[1:] if not a.startswith("hydra.")], "ckpt_path=last"))
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["global_step"] == 24 and metrics["batches_trained"] == 12
    # 2 batches per epoch: 12 batches end in epoch 5, saved before its own scheduler step, as
    # an uninterrupted run saves it: the schedule (5 constant epochs, then linear over 6) is
    # at epoch 5, lr 2e-4 x 5/6. (Resumed from the checkpoint at epoch 1's last batch, it once
    # lagged one epoch behind.)
    final = torch.load(last, weights_only=True)
    assert final["epoch"] == 5 and [s["last_epoch"] for s in final["lr_schedulers"]] == [5, 5]
    assert final["lr_schedulers"][0]["_last_lr"] == [pytest.approx(2e-4 * 5 / 6, rel=1e-9)]


@pytest.mark.slow
def test_ddp_two_processes_disjoint_samples_one_checkpoint(tmp_path):
    run_dir = tmp_path / "ddp"
    res = subprocess.run([EXE, "experiment=smoke", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
                          "data.source_kwargs.n_train=8", "train_steps=4", "callbacks.progress_bar=null",
                          f"hydra.run.dir={run_dir}"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    seen = {}
    for rank in (0, 1):
        rows = [json.loads(x) for x in (run_dir / "ledger" / f"train_rank{rank}.jsonl").read_text().splitlines()]
        seen[rank] = {(r["epoch"], r["index"]) for r in rows}
        assert len(rows) == 8  # 4 batches of 2 per rank
    assert not seen[0] & seen[1]
    assert {e for e, _ in seen[0]} == {0, 1}  # a new epoch draws new samples
    assert [p.name for p in (run_dir / "checkpoints").glob("last*.ckpt")] == ["last.ckpt"]
    assert not list(tmp_path.glob("**/ddp/*/checkpoints"))


@pytest.mark.slow
def test_multirun_two_jobs_two_folders(tmp_path):
    sweep = tmp_path / "sweep"
    res = subprocess.run([EXE, "-m", "experiment=smoke", "model.losses.l1=10,100", "train_steps=2",
                          "callbacks.progress_bar=null", f"hydra.sweep.dir={sweep}"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert len(jobs) == 2 and all("model.losses.l1=" in p.name for p in jobs)
    for job in jobs:
        assert (job / "checkpoints" / "last.ckpt").is_file() and (job / "metrics.json").is_file()


BAD_CONFIGS = [("physics.water_types=[I,IV]", "unknown water type 'IV'"),
               ("ckpt_path=/nonexistent/run.ckpt", "no such checkpoint to resume from"),
               ("data=nyu", "data source 'nyu' needs source_kwargs.path"),
               ("data.batch_size=0", "data.batch_size must be an integer >= 1"),
               ("data.grey_balance=[0.9,0.1]", "data.grey_balance must be [low, high]"),
               ("data.grey_balance=abc", "data.grey_balance must be [low, high]"),
               ("data.render_backend=fast", "unknown render backend 'fast'"),
               ("physics.depth_m=abc", "physics.depth_m must be [lo, hi] with 0 <= lo <= hi"),
               ("physics.exposure_target=[0.3,0.1]", "physics.exposure_target must be [lo, hi]"),
               ("data.flip=maybe", "data.flip must be true or false"),
               ("data.crop_size=72", "not a multiple of the network's downsample_factor"),
               ("data.grey_balance_scope=photo", "data.grey_balance_scope must be one of crop"),
               ("data.stretch=2", "data.stretch must be a number in [0, 1]"),
               ("model.gan_mode=bad", "unknown gan_mode 'bad'"),
               ("+model.losses.veil=1", "model.losses.veil needs a network with a global branch"),
               ("model.discriminator=null", "model.losses.gan and model.discriminator go together"),
               ("model.net._target_=os.system", "model.net: unknown network 'os.system'"),
               ("+model.losses.l2=1", "model.losses: unknown term 'l2'"),
               ("model.optimizer._target_=torch.optim.Nope", "model.optimizer {'_target_': 'torch.optim.Nope'")]


def _train_error(tmp_path, capsys, *overrides) -> str:
    """ruig-train's one-line error for ``overrides``, in-process (as test_bad_config_value_one_line_error)."""
    from ruig.cli.app import report_user_errors

    cfg = cfg_for(tmp_path, "experiment=smoke", "logger=none", "callbacks.progress_bar=null", *overrides)
    with pytest.raises(SystemExit) as exit_:
        report_user_errors("ruig-train")(train)(cfg)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "Traceback" not in err, err[-1500:]
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("arg,message", BAD_CONFIGS)
def test_bad_config_value_one_line_error(tmp_path, capsys, arg, message):
    # in-process: what ruig-train runs after Hydra composed the config (the subprocess test
    # below runs the program itself)
    last = _train_error(tmp_path, capsys, *arg.split())
    assert last.startswith("ruig-train: error: ") and message in last


@pytest.mark.slow
def test_bad_config_value_one_line_error_from_the_program(tmp_path):
    res = subprocess.run([EXE, "experiment=smoke", "model.gan_mode=bad", f"hydra.run.dir={tmp_path}"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert "unknown gan_mode 'bad'" in lines[-1] and "Traceback" not in res.stderr


def test_misspelt_key_fails_at_composition(tmp_path):
    res = subprocess.run([EXE, "experiment=smoke", "model.lamda_l1=3", f"hydra.run.dir={tmp_path}"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "lamda_l1" in res.stderr


def test_logger_none_keeps_validation_grids_in_the_run_folder(smoke_ckpt):
    run = smoke_ckpt.parent.parent  # conftest trains with logger=none
    assert list((run / "val_samples").glob("*.png"))
    assert not (Path.cwd() / "val_samples").exists()


@pytest.mark.slow
def test_last_checkpoint_is_the_final_state_even_without_a_new_best(tmp_path):
    """Monitoring the input's PSNR, which is the same every epoch (fixed validation samples),
    no epoch after the first is a new best, so Lightning's own ModelCheckpoint would leave
    last.ckpt at that first epoch."""
    cfg = cfg_for(tmp_path, "experiment=smoke", "train_steps=6", "callbacks.model_checkpoint.monitor=val/input_psnr",
                  "callbacks.progress_bar=null", "logger=none")
    train(cfg)
    state = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)
    assert state["global_step"] == 12  # 6 batches, a D and a G step each
    best = [p for p in (tmp_path / "checkpoints").glob("epoch*.ckpt")]
    assert len(best) == 1 and torch.load(best[0], weights_only=True)["global_step"] < 12


class _Payload:
    """A pickle that, when unpickled, creates the file it names (what an attacker's would do)."""

    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        return (Path.touch, (Path(self.target),))


@pytest.mark.parametrize("kind", ["payload", "truncated", "weights"])
def test_resume_reads_the_checkpoint_weights_only_whatever_the_environment(tmp_path, smoke_ckpt, kind, capsys,
                                                                           monkeypatch):
    # A crafted checkpoint must not run code even with TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1;
    # a truncated one or exported weights are refused in one line naming the file.
    marker = tmp_path / "pwned"
    bad = tmp_path / "run.ckpt"
    if kind == "payload":
        # (unpickled without weights_only, this dict creates ``marker``: checked by hand)
        torch.save({"state_dict": {}, "optimizer_states": [], "loops": {}, "x": _Payload(marker)}, bad)
    elif kind == "truncated":
        bad.write_bytes(Path(smoke_ckpt).read_bytes()[:5000])
    else:
        torch.save({"state_dict": {}, "hyper_parameters": {}}, bad)  # not a training checkpoint
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    last = _train_error(tmp_path / "out", capsys, f"ckpt_path={bad}")
    assert not marker.exists()
    assert str(bad) in last


def test_resume_refuses_a_corrupt_last_checkpoint_in_one_line(tmp_path, capsys):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"PK\x03\x04 not really a zip")
    assert "last.ckpt" in _train_error(tmp_path, capsys, "ckpt_path=last")


def test_ctrl_c_in_training_leaves_ctrl_c_working(tmp_path, monkeypatch):
    """A KeyboardInterrupt in fit: Lightning ignores SIGINT during its shutdown, exits with
    status 1, and its teardown puts the handler back, so that in a notebook, which goes on
    after the SystemExit, the next Ctrl-C still interrupts."""
    from ruig.lit.module import RestorerModule

    def interrupted(self, batch, batch_idx):
        raise KeyboardInterrupt

    monkeypatch.setattr(RestorerModule, "training_step", interrupted)
    cfg = cfg_for(tmp_path, "experiment=smoke", "logger=none", "callbacks.progress_bar=null")
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(SystemExit) as exit_:
            train(cfg)
        assert exit_.value.code == 1
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, before)
