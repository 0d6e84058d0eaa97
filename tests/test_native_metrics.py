"""The C kernel of the metrics against the torch code it stands in for, its build and fallback."""

from __future__ import annotations

import functools
import importlib
import math
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from ruig import native
from ruig.errors import InvalidParameterError
from ruig import threads
from ruig.metrics import ccf, uciqe, uiqm
from ruig.metrics import kernel as mk
from ruig.metrics.common import kernel_levels

BUILT = native.library_path("ruig.metrics", "metric_kernel") is not None
MODULES = {name: importlib.import_module(f"ruig.metrics.{name}") for name in ("uiqm", "uciqe", "ccf")}
METRICS = {"uiqm": uiqm, "uciqe": uciqe, "ccf": ccf}
needs_cc = pytest.mark.skipif(not BUILT, reason="the metric kernel was not built at install time (no C compiler)")


def _torch_path(monkeypatch, metric, *args, **kw):
    return METRICS[metric](*args, backend="torch", **kw)


def _both(monkeypatch, metric, x, **kw):
    """(kernel result, torch result), checking that the first really went through the kernel."""
    kern = mk.kernel()
    calls = []
    entry = {"uiqm": "uiqm_paper", "uciqe": "uciqe_matlab", "ccf": "ccf_ci"}[metric]
    with monkeypatch.context() as m:
        real = getattr(mk.MetricKernel, entry)
        m.setattr(kern, entry, lambda *a, **k: calls.append(1) or real(kern, *a, **k))
        got = METRICS[metric](x, backend="kernel", **kw)
    assert calls, f"{metric} did not use the kernel"
    return got, _torch_path(monkeypatch, metric, x, **kw)


def _assert_same(got, ref, rel=1e-11, abs_=1e-12):
    if isinstance(got, tuple):
        _assert_same(got[0], ref[0], rel, abs_)
        for a, b in zip(got[1], ref[1]):
            _assert_same(a, b, rel, abs_)
        return
    torch.testing.assert_close(got, ref, rtol=rel, atol=abs_, equal_nan=True)


@pytest.fixture(scope="module")
def photos(shared_dir):
    folder = shared_dir / "data" / "real_underwater"
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))[:3]
    assert files, f"no photographs in {folder}"
    return [torch.from_numpy(np.array(Image.open(p).convert("RGB"))).permute(2, 0, 1)[None] for p in files]


def test_kernel_was_built_here():
    if not BUILT:
        pytest.fail("the metric kernel was not built at install time: it cannot be checked")
    k = mk.kernel()
    assert k is not None and k.path.is_file() and k.path.parent == native.source_path("ruig.metrics", "x").parent
    if native.x86_level() in native.X86_LEVELS:  # the build for this CPU's level, not the default one
        assert k.level == native.x86_level() and native.x86_level().replace("-", "_") in k.path.name


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("metric", ["uiqm", "uciqe", "ccf"])
def test_kernel_equals_torch_code_on_photographs(monkeypatch, photos, metric):
    for x in photos:  # full resolution, uint8
        got, ref = _both(monkeypatch, metric, x, components=True)
        _assert_same(got, ref)


@needs_cc
@pytest.mark.parametrize("metric", ["uiqm", "uciqe", "ccf"])
@pytest.mark.parametrize("shape", [(3, 97, 131), (1, 64, 64), (2, 200, 71), (1, 130, 523)])
def test_kernel_equals_torch_code_on_odd_sizes_and_batches(monkeypatch, metric, shape):
    b, h, w = shape
    gen = torch.Generator().manual_seed(h * w)
    x = torch.rand(b, 3, h, w, generator=gen)
    x[0, :, : h // 2, : w // 3] = 0.5  # a flat region: ties in FADE's local means, no Canny edges
    x[-1, :, h // 2 :, :] = torch.linspace(0, 1, w)  # an even slope: local means equal to the pixel
    got, ref = _both(monkeypatch, metric, x, components=True, **({} if metric == "uciqe" else {"nan_policy": "nan"}))
    _assert_same(got, ref)
    as64 = METRICS[metric](x.double(), **({} if metric == "uciqe" else {"nan_policy": "nan"}))
    _assert_same(as64, got[0])  # float64 input quantises to the same levels


@needs_cc
def test_kernel_matches_torch_on_degenerate_images(monkeypatch):
    const = torch.full((2, 3, 72, 96), 0.25)
    const[1, 1] = 0.75
    got, ref = _both(monkeypatch, "uiqm", const, components=True)
    _assert_same(got, ref)
    got, ref = _both(monkeypatch, "uciqe", const, components=True)
    # sigma_c is the square root of a mean that is 0 here: a rounding residue of ~1e-16 in
    # the mean (summed over pixels by one path, over histogram bins by the other) becomes ~1e-8
    _assert_same(got, ref, abs_=5e-8)
    assert float(got[1][0][0]) < 5e-8
    with pytest.raises(ValueError, match=r"ccf\[matlab\]: undefined"):
        ccf(const)
    _assert_same(ccf(const, nan_policy="nan"), _torch_path(monkeypatch, "ccf", const, nan_policy="nan"))
    # flat shapes on a textured ground: rows with many tie pixels take FADE's whole-row chain,
    # rows with few the per-pixel one; both must give the torch code's features
    gen = torch.Generator().manual_seed(7)
    shapes = torch.rand(1, 3, 160, 224, generator=gen) * 0.2 + 0.4
    shapes[..., 20:90, 30:200] = 0.3
    shapes[..., 100:150, 60:120] = torch.tensor([0.8, 0.5, 0.2])[:, None, None]
    got, ref = _both(monkeypatch, "ccf", shapes, components=True)
    _assert_same(got, ref)
    tiny = torch.rand(1, 3, 12, 30, generator=torch.Generator().manual_seed(1))  # no CONI block, FADE on 8x24
    got, ref = _both(monkeypatch, "ccf", tiny, nan_policy="nan", components=True)
    assert torch.isnan(got[0]).all()
    _assert_same(got[1], ref[1])


@pytest.mark.parametrize("path", ["kernel", "torch"])
def test_uiqm_under_its_block_size_is_undefined_not_a_crash(monkeypatch, path):
    monkeypatch.setattr(sys.modules[__name__], "uiqm", functools.partial(uiqm, backend="auto" if path == "kernel" else path))
    x = torch.rand(2, 3, 7, 40, generator=torch.Generator().manual_seed(3))
    with pytest.raises(ValueError, match=r"uiqm\[paper\]: undefined, image under 8 px \(no 8x8 block\)"):
        uiqm(x)
    assert torch.isnan(uiqm(x, nan_policy="nan")).all() and uiqm(x, nan_policy="nan").shape == (2,)
    with pytest.raises(ValueError, match=r"uiqm\[funiegan\]: undefined, image under 10 px"):
        uiqm(x[..., :9, :], "funiegan")
    assert torch.isfinite(uiqm(x[..., :8], "xueleichen")).all()  # ceil tiling: any size has a block
    with pytest.raises(InvalidParameterError, match=r"metrics take \(B, 3, H, W\) sRGB images, got shape \(2, 1, 7, 40\)"):
        uiqm(x[:, :1])  # a wrong shape is named as such, small or not
    assert torch.isfinite(uiqm(torch.rand(1, 3, 8, 8, generator=torch.Generator().manual_seed(4)))).all()


@needs_cc
def test_non_finite_input_goes_to_the_torch_code(monkeypatch):
    x = torch.rand(1, 3, 40, 40, generator=torch.Generator().manual_seed(2))
    x[0, 0, 3, 3] = float("nan")
    kern = mk.kernel()
    assert kern.levels(x) is None and kernel_levels(x) is None
    assert kernel_levels(x.double()) is None
    ok = x.nan_to_num(0.5)
    q = kern.levels(ok)
    torch.testing.assert_close(q, torch.round(ok.double() * 255).clamp(0, 255).to(torch.uint8), rtol=0, atol=0)


@needs_cc
def test_levels_round_and_clip_as_the_torch_code():
    x = torch.tensor([0.5, 0.25, -0.2, 1.3, 1 / 255, 254.4 / 255, 1.0, 0.75], dtype=torch.float32)
    x = x.reshape(1, 1, 1, -1).expand(1, 3, 1, -1)
    q = mk.kernel().levels(x)[0, 0, 0].tolist()
    assert q == [128, 64, 0, 255, 1, 254, 255, 191]  # 127.5 -> 128, 63.75 -> 64, 191.25 -> 191
    assert q == torch.round(x[0, 0, 0].double() * 255).clamp(0, 255).tolist()


@needs_cc
def test_octave_canny_counts_equal_the_torch_detector():
    """The kernel's Canny is Octave's, pixel for pixel: its exact counts (nothing cut short)
    equal the torch detector's on every block of a photograph-like image."""
    C = MODULES["ccf"]
    gen = torch.Generator().manual_seed(4)
    x = torch.rand(1, 3, 192, 256, generator=gen)
    x = torch.nn.functional.avg_pool2d(x, 5, 1, 2)  # smoother, with real edges and flat parts
    x[..., :64, :64] = 0.3
    q8 = torch.round(x * 255).to(torch.uint8)
    tabs = C._native_tables()
    kern = mk.kernel()
    gray = kern.octave_gray(q8[0], tabs["gray"])
    torch.testing.assert_close(gray.double(), C.octave_gray(q8.double())[0], rtol=0, atol=0)
    counts, rms = kern.coni_octave(gray, tabs["gauss16"], 1 << 30)
    planes = C.blocks_crop(gray.double()[None], 64).reshape(-1, 64, 64)
    expected = C.octave_canny_edges(planes).flatten(1).sum(-1)
    assert counts.tolist() == expected.tolist()
    assert counts[0] == 0 and (counts[1:] > 0).all()
    torch.testing.assert_close(rms, planes.flatten(1).std(-1, correction=0), rtol=1e-13, atol=0)
    cut, _ = kern.coni_octave(gray, tabs["gauss16"], 9)
    assert ((cut >= 9) == (expected >= 9)).all() and (cut[expected < 9] == expected[expected < 9]).all()


@needs_cc
def test_threads_and_batches_give_the_same_values(monkeypatch, photos):
    x = photos[0]
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = [f(x) for f in (uiqm, uciqe, ccf)]
        torch.set_num_threads(2)
        two = [f(x) for f in (uiqm, uciqe, ccf)]
    finally:
        torch.set_num_threads(before)
    for a, b in zip(one, two):
        torch.testing.assert_close(a, b, rtol=1e-13, atol=0)  # histograms add up exactly; sums in parts
    small = torch.rand(3, 3, 80, 96, generator=torch.Generator().manual_seed(5))
    for f in (uiqm, uciqe, ccf):
        torch.testing.assert_close(f(small), torch.cat([f(small[i:i + 1]) for i in range(3)]), rtol=1e-13, atol=0)


@needs_cc
def test_fade_scratch_is_reused_between_images():
    kern = mk.load_kernel(mk.kernel().path)  # a fresh instance: nothing kept yet
    first = kern._scratch(1000)
    assert kern._scratch(900) is first and kern._scratch(2000) is not first
    assert kern._scratch(mk.SCRATCH_KEPT_BYTES // 8 + 1) is not kern._scratch(mk.SCRATCH_KEPT_BYTES // 8 + 1)  # not kept


def test_a_kernel_not_built_falls_back_with_a_warning(monkeypatch):
    monkeypatch.setattr(native, "library_path", lambda package, name: None)
    mk.kernel.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="the metric kernel is not available \\(it was not built when RUIG "
                                                "was installed.*; UIQM, UCIQE and CCF use the slower torch code"):
            assert mk.kernel() is None
        x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(6))
        assert math.isfinite(float(uiqm(x))) and math.isfinite(float(uciqe(x)))
        with pytest.raises(InvalidParameterError, match="not available"):
            uiqm(x, backend="kernel")
    finally:
        mk.kernel.cache_clear()


def test_switch_off(monkeypatch):
    monkeypatch.setenv("RUIG_NATIVE", "0")
    mk.kernel.cache_clear()
    try:
        assert mk.kernel() is None
        assert kernel_levels(torch.zeros(1, 3, 8, 8)) is None
    finally:
        mk.kernel.cache_clear()


@pytest.mark.slow
@needs_cc
def test_baseline_build_gives_the_same_values(tmp_path, monkeypatch, photos):
    """The default-target build (what a CPU without AVX runs) gives the metrics of the build
    for this machine's level."""
    lib = native.compile_library(native.source_path("ruig.metrics", "metric_kernel"), tmp_path / "baseline.so",
                                 mk.EXTRA_FLAGS)
    assert lib is not None
    k = mk.load_kernel(lib)
    assert k.level == "default"
    x = photos[0][..., :300, :400]
    ref = [f(x) for f in (uiqm, uciqe, ccf)]
    with monkeypatch.context() as m:
        m.setattr(mk, "kernel", lambda: k)
        got = [f(x) for f in (uiqm, uciqe, ccf)]
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-13)


def test_torch_single_threaded_restores_the_thread_count_and_keeps_the_parts():
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with pytest.raises(RuntimeError, match="inside"):
            with threads.torch_single_threaded():
                assert torch.get_num_threads() == 1 and threads.parallel_parts() == 2
                with threads.torch_single_threaded():  # nested: still the outer count for the kernel
                    assert threads.parallel_parts() == 2
                raise RuntimeError("inside")
        assert torch.get_num_threads() == 2 and threads.parallel_parts() == 2
        torch.set_num_threads(1)
        assert threads.parallel_parts() == 1
    finally:
        torch.set_num_threads(before)


def test_in_parallel_keeps_the_order_and_nested_calls_run_inline():
    import threading

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        seen = set()

        def task(i):
            seen.add(threading.get_ident())
            inner = threads.in_parallel([lambda: i, lambda: -i])  # inside a task: no new threads
            return i, inner

        out = threads.in_parallel([lambda i=i: task(i) for i in range(7)])
        assert out == [(i, [i, -i]) for i in range(7)]
        assert len(seen) == 2
    finally:
        torch.set_num_threads(before)


@needs_cc
@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs fork")
def test_a_forked_child_scores_with_threads_of_its_own():
    import multiprocessing as mp

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        x = torch.rand(1, 3, 96, 128, generator=torch.Generator().manual_seed(8))
        parent = float(ccf(x))  # the parent's pool now exists
        with mp.get_context("fork").Pool(1) as pool:
            child = pool.apply_async(_score_with_two_threads, (x,)).get(timeout=120)
        assert child == pytest.approx(parent, rel=1e-13)
    finally:
        torch.set_num_threads(before)


def _score_with_two_threads(x):
    torch.set_num_threads(2)
    return float(ccf(x))


@pytest.mark.parametrize("cls", ["UIQM", "UCIQE", "CCF"])
def test_metric_class_refuses_an_unknown_backend_when_made(cls):
    """A misspelt backend fails where the metric is made, not at its first update."""
    import ruig.metrics as metrics
    from ruig.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="unknown metric backend 'gpu'; valid choices: auto, kernel, torch"):
        getattr(metrics, cls)(backend="gpu")
    assert getattr(metrics, cls)(backend="torch").backend == "torch"
