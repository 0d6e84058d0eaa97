"""UIQM and UCIQE against the reference values of shared/metrics, plus invariances."""

from __future__ import annotations

import functools
import hashlib
import json
import re
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.metrics import CCF, UCIQE, UIQM, ccf, uciqe, uiqm
from ruig.metrics.kernel import kernel as metric_kernel
from ruig.metrics.uciqe import srgb_to_xyz_d50_matrix


@pytest.fixture(params=["kernel", "torch"])
def metric_path(request, monkeypatch):
    """Runs a test through the C kernel (the default conventions' CPU path) and again through
    the torch code, so that both meet the references."""
    if request.param == "kernel" and metric_kernel() is None:
        pytest.fail("the metric kernel was not built at install time: it cannot be checked")
    here = sys.modules[__name__]
    backend = "auto" if request.param == "kernel" else "torch"  # auto: the kernel where it serves
    for name, fn in (("uiqm", uiqm), ("uciqe", uciqe), ("ccf", ccf), ("UIQM", UIQM), ("UCIQE", UCIQE), ("CCF", CCF)):
        monkeypatch.setattr(here, name, functools.partial(fn, backend=backend))
    return request.param


@pytest.fixture(scope="module")
def references(shared_dir):
    data = json.loads((shared_dir / "metrics" / "data" / "reference_values.json").read_text())["images"]
    out = []
    for name, entry in data.items():
        arr = np.array(Image.open(shared_dir.parent / entry["path"]).convert("RGB"))
        assert hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest() == entry["pixels_sha256"], name
        out.append((name, torch.from_numpy(arr).permute(2, 0, 1)[None], entry))
    assert len(out) == 45
    return out


@pytest.fixture
def reference_cases(references, metric_path):
    """The reference images a path is checked on: all 45 for the C kernel (the default CPU
    path); for the torch code, the first image of each size below 4 Mpixel and every image
    with an undefined reference (9 s instead of 80 s for CCF: the torch code is the GPU and
    fallback path, and is compared with the kernel on photographs in test_native_metrics)."""
    return references if metric_path == "kernel" else torch_reference_cases(references)


def torch_reference_cases(references):
    seen, out = set(), []
    for name, x, ref in references:
        size = tuple(x.shape[-2:])
        undefined = any(isinstance(v, dict) and v.get("value") is None for v in ref.values())
        if undefined or (size not in seen and size[0] * size[1] < 4_000_000):
            seen.add(size)
            out.append((name, x, ref))
    return out


@pytest.mark.slow
def test_uiqm_funiegan_and_paper_match_references(reference_cases, metric_path):
    for name, x, ref in reference_cases:
        value, (c1, c2, c3) = uiqm(x, "funiegan", components=True)
        # §1.1: without the float32 recipe UIQM moves by at most 5e-5 (absolute)
        assert float(value) == pytest.approx(ref["funiegan_UIQM"]["value"], abs=6e-5), name
        assert float(c2) == pytest.approx(ref["funiegan_UIQM"]["uism"], rel=1e-6), name
        assert float(c3) == pytest.approx(ref["funiegan_UIQM"]["uiconm"], rel=1e-6, abs=1e-9), name
        if metric_path == "torch":  # a convention the kernel does not serve: torch code on either path
            assert float(uiqm(x, "paper")) == pytest.approx(ref["clean_paper_UIQM"]["value"], rel=1e-6), name


@pytest.mark.slow
def test_uiqm_xueleichen_matches_reference_and_is_undefined_where_it_errored(references):
    for name, x, ref in torch_reference_cases(references):  # a torch-only convention
        r = ref["xueleichen_UIQM"]
        if r["value"] is None:
            assert torch.isnan(uiqm(x, "xueleichen", nan_policy="nan")).all(), name
            with pytest.raises(ValueError, match=r"uiqm\[xueleichen\]: undefined, an 8x8 block is entirely black"):
                uiqm(x, "xueleichen")
        else:
            assert float(uiqm(x, "xueleichen")) == pytest.approx(r["value"], abs=2e-4), name  # the reference tolerance, docs/metrics.md


@pytest.mark.slow
def test_uciqe_matlab_and_paper_match_references(reference_cases, metric_path):
    for name, x, ref in reference_cases:
        if metric_path == "torch":  # a convention the kernel does not serve: torch code on either path
            assert float(uciqe(x, "matlab")) == pytest.approx(ref["bility_matlab_UCIQE"]["value"], rel=1e-3), name
        assert float(uciqe(x)) == pytest.approx(ref["bility_matlab_UCIQE"]["value"], rel=1e-6), name
        assert float(uciqe(x, "paper")) == pytest.approx(ref["clean_paper_UCIQE"]["value"], rel=1e-6), name


@pytest.mark.slow
def test_ccf_matches_octave_reference(reference_cases):
    for name, x, ref in reference_cases:
        value, (ci, coni, density) = ccf(x, components=True)
        r = ref["zhenglab_matlab_CCF"]
        assert float(value) == pytest.approx(r["value"], rel=1e-6), name  # target 2 %; reached ~1e-9
        assert float(ci) == pytest.approx(r["colourfulness"], rel=1e-6), name
        assert float(coni) == pytest.approx(r["contrast"], rel=1e-6), name
        assert float(density) == pytest.approx(r["fade"], rel=1e-6), name


def test_ccf_undefined_cases_and_flat_blocks(metric_path):
    small = torch.rand(1, 3, 40, 90)
    with pytest.raises(ValueError, match=r"ccf\[matlab\]: undefined"):
        ccf(small)
    flat = torch.full((2, 3, 64, 64), 0.4)
    flat[1] = torch.rand(3, 64, 64, generator=torch.Generator().manual_seed(0))
    out = ccf(flat, nan_policy="nan")
    assert torch.isnan(out[0]) and torch.isfinite(out[1])  # a constant block never qualifies


def test_bradford_matrix_matches_spec():
    expected = torch.tensor([[0.436028538882, 0.385099053993, 0.143072407125],
                             [0.222437683976, 0.716941532886, 0.060620783138],
                             [0.013897442995, 0.097076374485, 0.713926182521]], dtype=torch.float64)
    torch.testing.assert_close(srgb_to_xyz_d50_matrix(), expected, atol=1e-11, rtol=0)


def test_batched_equals_single_and_float_input_quantised(references, metric_path):
    xs = [x for _, x, _ in references if tuple(x.shape[-2:]) == (256, 256)][:4]
    batch = torch.cat(xs)
    torch.testing.assert_close(uiqm(batch), torch.cat([uiqm(x) for x in xs]))
    torch.testing.assert_close(uciqe(batch.float() / 255), uciqe(batch))


def test_invariances_and_degenerate_cases(metric_path):
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(1, 3, 64, 80, generator=gen)
    # UIQM and UCIQE(paper) of an image and of its left-right mirror: the statistics are
    # order-free, but block tilings are not; with 80 = 8 x 10 columns crop tiling covers all.
    assert float(uciqe(x.flip(-1))) == pytest.approx(float(uciqe(x)), rel=1e-12)
    const = torch.full((1, 3, 40, 40), 0.3)
    with pytest.raises(ValueError, match=r"uiqm\[funiegan\]: undefined, a colour channel is constant"):
        uiqm(const, "funiegan")
    assert torch.isnan(uiqm(torch.cat([const, x[..., :40, :40]]), "funiegan", nan_policy="nan"))[0]
    assert torch.isfinite(uiqm(const, "paper")).all() and float(uiqm(const, "paper")) == pytest.approx(0.0, abs=1e-9)
    # more contrast, higher UIQM (paper): a stretched image beats a washed-out one
    washed = 0.45 + 0.1 * x
    assert float(uiqm(x)) > float(uiqm(washed))
    with pytest.raises(UnknownNameError, match="valid choices: paper, funiegan, xueleichen"):
        uiqm(x, "matlab")


def test_metric_classes_accumulate(metric_path):
    gen = torch.Generator().manual_seed(1)
    a, b = torch.rand(2, 3, 32, 32, generator=gen), torch.rand(3, 3, 32, 32, generator=gen)
    m = UIQM()
    m.update(a)
    m.update(b)
    assert float(m.compute()) == pytest.approx(float(uiqm(torch.cat([a, b])).mean()), rel=1e-12)
    u = UCIQE("paper")
    u.update(a)
    assert float(u.compute()) == pytest.approx(float(uciqe(a, "paper").mean()), rel=1e-12)
    c = CCF()
    big = torch.rand(2, 3, 64, 128, generator=gen)
    c.update(big)
    assert float(c.compute()) == pytest.approx(float(ccf(big).mean()), rel=1e-12)


def _chain_local_mean(x):
    """§A.4 literally: 7x7 window, replicate borders, column 6..0 then row 6..0."""
    import torch.nn.functional as F
    from ruig.metrics.ccf import _gauss7

    w, (h, wd) = _gauss7(), x.shape[-2:]
    xp = F.pad(x.unsqueeze(1), (3, 3, 3, 3), mode="replicate").squeeze(1)
    out = torch.zeros_like(x)
    for c in range(6, -1, -1):
        for r in range(6, -1, -1):
            out = out + w[r][c] * xp[:, r : r + h, c : c + wd]
    return out


def test_fade_local_means_keep_the_reference_chains_signs_and_residues():
    from ruig.metrics.ccf import _local_mean_and_square

    gen = torch.Generator().manual_seed(3)
    ramp = (torch.arange(90, dtype=torch.float64) % 7).expand(1, 60, 90) + torch.arange(60.0)[:, None].double()
    steps = torch.randint(0, 3, (1, 6, 9), generator=gen).double().repeat_interleave(10, 1).repeat_interleave(10, 2)
    cases = [torch.full((1, 30, 40), 77.0, dtype=torch.float64), ramp, steps,
             torch.randint(0, 256, (2, 50, 70), generator=gen).double()]
    for x in cases:
        mu, sq = _local_mean_and_square(x)
        ref_mu, ref_sq = _chain_local_mean(x), _chain_local_mean(x * x)
        assert torch.equal(x - mu >= 0, x - ref_mu >= 0) and torch.equal(x - mu <= 0, x - ref_mu <= 0)
        tie = (x - ref_mu).abs() < 1e-9
        assert torch.equal(sq[tie], ref_sq[tie]) and torch.equal(mu[tie], ref_mu[tie])  # residues bit-exact
        torch.testing.assert_close(mu, ref_mu, rtol=0, atol=1e-11)
        torch.testing.assert_close(sq, ref_sq, rtol=1e-13, atol=1e-9)


def test_canny_hysteresis_search_equals_repeated_dilation():
    import torch.nn.functional as F
    from ruig.metrics.ccf import _ALONG, _hysteresis

    def dilation(candidate, visited, direction):  # the plain fixed point, whole planes per step
        def at(t, di, dj):
            return F.pad(t, (1, 1, 1, 1))[:, 1 + di : 1 + di + t.shape[1], 1 + dj : 1 + dj + t.shape[2]]
        while True:
            grown = visited.clone()
            for k, steps in _ALONG.items():
                src = (visited & (direction == k)).double()
                for di, dj in steps:
                    grown |= candidate & (at(src, -di, -dj) > 0)
            if torch.equal(grown, visited):
                return visited
            visited = grown

    gen = torch.Generator().manual_seed(5)
    for density in (0.3, 0.6, 0.9):
        value = torch.rand(6, 40, 50, generator=gen)
        candidate = torch.rand(6, 40, 50, generator=gen) < density
        strong = candidate & (value > 0.97)
        direction = torch.randint(0, 4, (6, 40, 50), generator=gen)
        got = _hysteresis(candidate, strong, direction)
        assert torch.equal(got, dilation(candidate, strong, direction))
        assert int(got.sum()) > int(strong.sum())  # it did grow


def test_sobel_of_levels_equals_kornia_bit_for_bit():
    import kornia
    from ruig.metrics.uiqm import sobel_levels

    q = torch.randint(0, 256, (2, 3, 37, 53), generator=torch.Generator().manual_seed(9)).double()
    ref = kornia.filters.spatial_gradient(q, mode="sobel", order=1, normalized=False)
    gx, gy = sobel_levels(q)
    assert torch.equal(gx, ref[:, :, 0]) and torch.equal(gy, ref[:, :, 1])


def test_matlab_canny_taps_are_the_specs():
    from ruig.metrics.ccf import matlab_canny_taps

    g, d = matlab_canny_taps()
    spec_g = [3.48134e-05, 5.44573e-04, 5.16676e-03, 2.97327e-02, 1.03777e-01, 2.19696e-01, 2.82096e-01]
    spec_d = [2.02998e-03, 1.02183e-02, 5.81167e-02, 1.96344e-01, 3.78239e-01, 3.55052e-01, 0.0]
    np.testing.assert_allclose(g[:7], spec_g, rtol=2e-5)
    np.testing.assert_allclose(g[6:], spec_g[::-1], rtol=2e-5)
    np.testing.assert_allclose(d[:7], spec_d, rtol=2e-5, atol=1e-12)
    np.testing.assert_allclose(d[6:], [-v for v in spec_d[::-1]], rtol=2e-5, atol=1e-12)


def test_matlab_canny_finds_a_step_and_respects_the_spec_bounds():
    from ruig.metrics.ccf import matlab_canny_edges

    step = torch.zeros(1, 64, 64, dtype=torch.float64)
    step[:, :, 32:] = 200.0
    edges = matlab_canny_edges(step)[0]
    cols = edges.any(0).nonzero().flatten().tolist()
    assert cols and set(cols) <= {31, 32} and int(edges.sum()) >= 60  # one line along the step, interior rows
    assert not matlab_canny_edges(torch.full((2, 64, 64), 9.0, dtype=torch.float64)).any()  # constant: none
    blocks = torch.randint(0, 256, (3, 64, 64), generator=torch.Generator().manual_seed(4)).double()
    blocks = torch.nn.functional.avg_pool2d(blocks[:, None], 5, 1, 2)[:, 0]
    edges = matlab_canny_edges(blocks)
    assert edges.any() and not edges[:, 0].any() and not edges[:, :, -1].any()


@pytest.mark.slow
def test_ccf_with_matlab_canny_equals_octave_where_every_block_qualifies(references):
    from ruig.metrics.ccf import contrast_index

    for name, x, ref in references[::3]:  # §3.3: every block of these images qualifies under both
        q = x.double()
        coni, undefined = contrast_index(q, canny="matlab")
        assert not bool(undefined) and float(coni) == pytest.approx(ref["zhenglab_matlab_CCF"]["contrast"], rel=1e-6), name
    with pytest.raises(UnknownNameError):
        ccf(references[0][1], canny="sobel")


def test_level_quantiles_equal_the_sorted_order_statistics():
    from ruig.metrics.common import level_quantile_pair, sorted_quantile_pair

    gen = torch.Generator().manual_seed(2)
    for n in (1, 7, 100, 1001, 65536):
        v = torch.randint(0, 256, (3, n), generator=gen).double()
        v[1] = 17.0  # a constant image
        got, ref = level_quantile_pair(v), sorted_quantile_pair(v)
        assert torch.equal(got[0], ref[0]) and torch.equal(got[1], ref[1]), n


@pytest.mark.parametrize("metric", [uciqe, uiqm, ccf])
def test_metrics_refuse_empty_integer_and_non_finite_images_in_one_line(metric):
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    nan = x.clone()
    nan[0, 1, 5, 5] = float("nan")
    cases = [(x[:0], "metrics take at least one image"), ((x * 255).round().long(), "got torch.int64"),
             (nan, "holds NaN or infinite pixels"), (x.clone().fill_(float("inf")), "holds NaN or infinite pixels")]
    if metric is not uiqm:  # UIQM names an image under its 8 px block as undefined first
        cases.append((x[..., :0, :], "at least one pixel"))
    for bad, message in cases:
        with pytest.raises(InvalidParameterError, match=re.escape(message)):
            metric(bad)
    levels = (x * 255).round()
    torch.testing.assert_close(metric(levels.to(torch.uint8)), metric(levels / 255))  # uint8 levels: the same image
