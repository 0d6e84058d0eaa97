"""Video restoration: the affine restorer's 8-bit kernel against its torch reference, the
temporal smoother, and ruig-restore on real video files made here with PyAV (rate, frame
count, size, rotation, audio, bad and truncated files, interruption)."""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from ruig.errors import InputFileError
from ruig.lit import load_restorer
from ruig.nn import AffineRestorer
from ruig.nn import affine_kernel
from ruig.nn.affine import apply_transforms, u8_to_tensor
from ruig.video import TemporalSmoother, is_cut, probe, restored_frames, thumbnail, transcode


def frames_of(n=12, h=48, w=64, seed=0):
    """A panning colour gradient with texture, cast blue-green."""
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 40, (h, w + 2 * n, 3))
    yy, xx = np.mgrid[0:h, 0 : w + 2 * n]
    base = np.stack([40 + 60 * xx / (w + 2 * n), 90 + 80 * yy / h, 120 + 0 * xx], -1)
    scene = np.clip(base + texture, 0, 255).astype(np.uint8)
    return [np.ascontiguousarray(scene[:, 2 * i : 2 * i + w]) for i in range(n)]


def make_clip(path, frames, rate=10, audio=False, rotation=0, codec="libx264"):
    h, w = frames[0].shape[:2]
    with av.open(str(path), "w") as out:
        v = out.add_stream(codec, rate=rate)
        v.width, v.height, v.pix_fmt = w, h, "yuv444p" if w % 2 or h % 2 else "yuv420p"
        if codec == "libx264":
            v.options = {"crf": "10", "preset": "ultrafast"}
        if rotation:
            v.set_display_rotation(rotation)
        a = out.add_stream("aac", rate=16000, layout="mono") if audio else None
        for i, rgb in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            frame.pts = i
            for p in v.encode(frame):
                out.mux(p)
        for p in v.encode(None):
            out.mux(p)
        if a is not None:
            t = np.arange(int(16000 * len(frames) / rate)) / 16000
            tone = (0.2 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)
            for k in range(0, len(tone) - 1023, 1024):
                af = av.AudioFrame.from_ndarray(tone[None, k : k + 1024], format="fltp", layout="mono")
                af.sample_rate, af.pts = 16000, k
                for p in a.encode(af):
                    out.mux(p)
            for p in a.encode(None):
                out.mux(p)
    return path


def decode_all(path):
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        frames = [(f.to_ndarray(format="rgb24"), f.pts, f.rotation) for f in c.decode(s)]
        return frames, {"rate": s.average_rate, "codec": s.codec_context.name}, bool(c.streams.audio)


# --------------------------------------------------------------------------- the kernel
def random_coeffs(gh=5, gw=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = torch.randn(3, 4, gh, gw, generator=g) * 0.3
    c[:, :3] += torch.eye(3)[:, :, None, None] * 1.5
    return c


@pytest.mark.parametrize("h,w", [(37, 53), (120, 161), (1, 1)])
def test_kernel_matches_the_torch_reference_within_one_level(h, w):
    if affine_kernel.kernel() is None:
        pytest.skip("the affine kernel was not built")
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    coeffs = random_coeffs()
    ref = apply_transforms(u8_to_tensor(image), coeffs[None])[0].permute(1, 2, 0).numpy()
    ref8 = (ref * 255 + 0.5).astype(np.uint8)
    out = affine_kernel.apply_u8(image, coeffs)
    diff = np.abs(out.astype(int) - ref8.astype(int))
    assert diff.max() <= 1 and (diff > 0).mean() < 0.01
    # a clipped-high and a clipped-low transform saturate exactly
    assert (affine_kernel.apply_u8(image, coeffs * 0 + torch.tensor(5.0)) == 255).all()
    assert (affine_kernel.apply_u8(image, coeffs * 0 - 1) == 0).all()


def test_kernel_fallback_is_the_torch_reference(monkeypatch):
    rng = np.random.default_rng(2)
    image = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    coeffs = random_coeffs(3, 4)
    monkeypatch.setattr(affine_kernel, "kernel", lambda: None)
    out = affine_kernel.apply_u8(image, coeffs)
    ref = apply_transforms(u8_to_tensor(image), coeffs[None])[0].permute(1, 2, 0).numpy()
    assert np.array_equal(out, (ref * 255 + 0.5).astype(np.uint8))
    with pytest.raises(Exception, match=r"\(H, W, 3\) uint8"):
        affine_kernel.apply_u8(image.astype(np.float32), coeffs)


def test_shipped_restorer_fast_path_matches_forward_within_one_level():
    net = load_restorer().net
    image = frames_of(1, 90, 130)[0]
    ref = (net(u8_to_tensor(image))[0].clamp(0, 1).permute(1, 2, 0).detach().numpy() * 255 + 0.5).astype(np.uint8)
    diff = np.abs(net.restore_u8(image).astype(int) - ref.astype(int))
    assert diff.max() <= 1


# --------------------------------------------------------------------------- smoothing
def test_smoother_averages_within_a_segment_and_restarts_at_a_cut():
    s = TemporalSmoother(sigma_frames=2.0)
    assert s.radius == 4
    out = []
    values = [0.0] * 10 + [10.0] * 10
    for i, v in enumerate(values):
        ready = s.push(i, f"frame{i}", torch.full((1,), v), cut=(i == 10))
        out += ready
        assert i - (out[-1][0] if out else -1) <= s.radius  # held back at most radius frames
    out += s.flush()
    assert [i for i, _, _ in out] == list(range(20)) and [f for _, f, _ in out] == [f"frame{i}" for i in range(20)]
    smoothed = [float(c) for _, _, c in out]
    assert smoothed == pytest.approx(values, abs=1e-5)  # nothing leaks across the cut
    # without the cut, the step is blurred: the frames beside it are mixed, symmetric about 5
    s = TemporalSmoother(sigma_frames=2.0)
    out = sum((s.push(i, None, torch.full((1,), v)) for i, v in enumerate(values)), []) + s.flush()
    sm = [float(c) for _, _, c in out]
    assert 0 < sm[9] < 5 < sm[10] < 10 and abs(sm[9] + sm[10] - 10) < 1e-5 and sm[0] == 0 and sm[19] == 10


def test_smoother_fills_frames_the_network_skipped_and_refuses_disorder():
    s = TemporalSmoother(sigma_frames=0.0, gap=2)
    out = s.push(0, None, torch.ones(1)) + s.push(1, None, None) + s.push(2, None, torch.full((1,), 3.0)) + s.flush()
    assert [float(c) for _, _, c in out] == [1.0, 1.0, 3.0]  # frame 1: the nearest frame's
    s = TemporalSmoother(sigma_frames=1.0)
    s.push(0, None, torch.ones(1))
    with pytest.raises(Exception, match="in order"):
        s.push(2, None, torch.ones(1))


def test_cut_detection_fires_on_a_new_scene_not_on_a_pan():
    clip = frames_of(3)
    t = [thumbnail(f) for f in clip]
    other = thumbnail(np.ascontiguousarray(255 - clip[0]))
    assert not is_cut(t[0], t[1], 0.15) and is_cut(t[0], other, 0.15)


def test_smoothing_removes_flicker_of_per_frame_transforms():
    """A restorer whose transforms jump at random each frame: smoothed, the output's mean
    colour moves far less from frame to frame."""

    class Jumpy(AffineRestorer):
        def coefficients(self, x, with_global=False):
            gain = 1 + 0.3 * torch.rand(())
            return torch.eye(3, 4)[None, :, :, None, None].repeat(1, 1, 1, 2, 2) * gain

    net = Jumpy(width=1, work_size=16)
    torch.manual_seed(0)
    clip = [frames_of(1)[0]] * 30

    def jitter(smooth_s):
        out = [f for _, f in restored_frames(net, iter(enumerate(clip)), rate=10, smooth_s=smooth_s)]
        means = np.array([f.reshape(-1, 3).mean(0) for f in out])
        return np.abs(np.diff(means, axis=0)).mean()

    assert jitter(0.5) < 0.25 * jitter(0.0)


# --------------------------------------------------------------------------- files
def restore(tmp_path, *overrides):
    from ruig.cli.restore import run

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        cfg = compose("restore", overrides=list(overrides))
    return run(cfg)


@pytest.mark.slow
def test_video_keeps_rate_count_size_rotation_audio_and_timestamps(tmp_path):
    clip = frames_of(15, 48, 64)
    src = tmp_path / "in"
    src.mkdir()
    make_clip(src / "dive.mkv", clip, rate=12, audio=True, rotation=90)
    make_clip(src / "odd.mp4", frames_of(6, 47, 63), rate=25)
    from PIL import Image

    Image.fromarray(clip[0]).save(src / "still.png")  # a folder may mix photographs and videos
    before = {p.name: p.read_bytes() for p in src.iterdir()}
    assert restore(tmp_path, f"input={src}", f"output={tmp_path / 'out'}") == 3
    assert Image.open(tmp_path / "out" / "still.png").size == (64, 48)
    got, stream, has_audio = decode_all(tmp_path / "out" / "dive.mkv")
    want, wstream, _ = decode_all(src / "dive.mkv")
    assert len(got) == len(want) == 15 and stream["rate"] == Fraction(12)
    assert got[0][0].shape == (48, 64, 3) and has_audio and stream["codec"] == "h264"
    assert [p for _, p, _ in got] == [p for _, p, _ in want]  # the same timestamps
    assert got[0][2] == want[0][2] == 90  # rotation metadata kept
    info = probe(tmp_path / "out" / "odd.mp4")
    assert (info.width, info.height, info.frames) == (63, 47, 6)
    # the restorer changed the colours (the input is cast blue-green): red up against green
    r_in, g_in = want[7][0][..., 0].mean(), want[7][0][..., 1].mean()
    r_out, g_out = got[7][0][..., 0].mean(), got[7][0][..., 1].mean()
    assert r_out / g_out > r_in / g_in + 0.1
    assert {p.name: p.read_bytes() for p in src.iterdir()} == before
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_video_frames_match_the_photo_path_when_not_smoothed(tmp_path):
    """smooth_s=0: each frame is restored by its own transforms, as a photograph of it would be."""
    clip = frames_of(4, 48, 64)
    make_clip(tmp_path / "c.mkv", clip, rate=10)
    frames = [f for f, _, _ in decode_all(tmp_path / "c.mkv")[0]]
    net = load_restorer().net
    out = [f for _, f in restored_frames(net, iter(enumerate(frames)), rate=10, smooth_s=0)]
    assert all(np.array_equal(o, net.restore_u8(f)) for o, f in zip(out, frames))


def test_default_network_every_is_close_to_the_network_on_every_frame():
    """ruig-restore's default runs the network on every 4th frame: with the default smoothing,
    the frames between take nearly the transforms that their own runs would have given. A
    1 s pan over the embedded Motorcycle photograph at 24 frames/s, 1 px (1 %) a frame; the
    network's runs are counted (the 1st, 5th, 9th, ... frame)."""
    import torch.nn.functional as F

    from ruig.cli.restore import RestoreConfig
    from ruig.data.embedded import motorcycle

    every = RestoreConfig.network_every
    assert every > 1
    photo = torch.from_numpy(motorcycle().rgb).permute(2, 0, 1)[None].float()
    small = F.interpolate(photo, size=(120, 178), mode="area")[0].permute(1, 2, 0).round().to(torch.uint8).numpy()
    clip = [np.ascontiguousarray(small[:, i : i + 106]) for i in range(24)]
    net = load_restorer().net
    runs, real = [], net.coefficients

    def restore(n):
        runs.clear()
        net.coefficients = lambda x, with_global=False: runs.append(1) or real(x, with_global)
        try:
            out = [f for _, f in restored_frames(net, iter(enumerate(clip)), rate=24, smooth_s=0.5, network_every=n)]
        finally:
            del net.coefficients
        return np.stack(out).astype(np.float64), len(runs)

    (dense, n_dense), (sparse, n_sparse) = restore(1), restore(every)
    assert (n_dense, n_sparse) == (24, 6)
    mse = np.mean((sparse - dense) ** 2)
    assert 10 * np.log10(255**2 / mse) > 45  # RMS under 1.5 levels (51.7 dB measured)
    assert np.mean(np.abs(sparse - dense) > 2) < 0.02  # 3 levels or more: under 2 % of the values


@pytest.mark.slow
def test_bad_truncated_existing_and_interrupted_videos(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    make_clip(src / "good.mkv", frames_of(8), rate=10)
    (src / "text.mp4").write_text("not a video at all")
    long = make_clip(tmp_path / "long.mkv", frames_of(60), rate=10)
    data = long.read_bytes()
    (src / "cut.mkv").write_bytes(data[: len(data) // 2])  # a copy cut off halfway
    with pytest.raises(SystemExit) as exit_:
        restore(tmp_path, f"input={src}", f"output={out}")
    assert exit_.value.code == 1
    assert (out / "good.mkv").is_file() and not (out / "text.mp4").exists() and not (out / "cut.mkv").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left
    with pytest.raises(InputFileError, match="not a readable video"):
        probe(src / "text.mp4")
    with pytest.raises(InputFileError, match=r"cut.mkv: ends after \d+ of the 60 frames"):
        transcode(src / "cut.mkv", tmp_path / "x.mkv")

    kept = (out / "good.mkv").read_bytes()
    (src / "text.mp4").unlink(), (src / "cut.mkv").unlink()
    assert restore(tmp_path, f"input={src}", f"output={out}") == 0  # kept, not redone
    assert (out / "good.mkv").read_bytes() == kept

    # interrupted mid-video: the old output stays as it was, no temporary is left
    def stop(frames):
        for i, f in frames:
            if i == 3:
                raise KeyboardInterrupt
            yield i, f

    from ruig.io import atomic_output

    with pytest.raises(KeyboardInterrupt):
        with atomic_output(out / "good.mkv", keep_suffix=True) as tmp:
            transcode(src / "good.mkv", tmp, stop)
    assert (out / "good.mkv").read_bytes() == kept and not [p for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("key,value,needle", [("crf", "60", "crf must be in"), ("preset", "quick", "preset must be"),
                                              ("network_every", "0", "network_every >= 1")])
def test_video_settings_refused_in_one_line(tmp_path, key, value, needle):
    make_clip(tmp_path / "a.mkv", frames_of(2), rate=10)
    with pytest.raises(SystemExit) as exit_:
        restore(tmp_path, f"input={tmp_path / 'a.mkv'}", f"output={tmp_path / 'out'}", f"{key}={value}")
    assert exit_.value.code == 2 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("suffix", [".mov", ".avi", ".flv", ".mp4"])
def test_every_container_round_trips(tmp_path, suffix):
    """Each container keeps its suffix, frame count, size and rate, and holds H.264 after."""
    codec = "flv" if suffix == ".flv" else "mpeg4"  # FLV1 (Sorenson H.263), as the reef cameras' clips
    src = make_clip(tmp_path / f"clip{suffix}", frames_of(10, 48, 64), rate=25, codec=codec)
    assert restore(tmp_path, f"input={src}", f"output={tmp_path / 'out'}") == 1
    info, before = probe(tmp_path / "out" / src.name), probe(src)
    assert (info.width, info.height, info.codec) == (64, 48, "h264")
    got, want = decode_all(tmp_path / "out" / src.name)[0], decode_all(src)[0]
    assert len(got) == len(want) == 10 and info.rate == before.rate == 25
    if suffix != ".avi":  # AVI stores no timestamps (FFmpeg numbers an H.264 AVI's frames from 1)
        assert [p for _, p, _ in got] == [p for _, p, _ in want]


def test_a_failed_video_write_is_an_output_error_that_stops_the_run(tmp_path):
    """A full disk while encoding is the same one-line error as for photographs (exit status
    2 from ruig-restore); FFmpeg's own refusals name the file."""
    import errno

    from ruig.errors import OutputFileError
    from ruig.video import _write_error

    err = _write_error(tmp_path / "a.mp4", OSError(errno.ENOSPC, "No space left on device"))
    assert isinstance(err, OutputFileError) and str(err) == f"{tmp_path / 'a.mp4'}: cannot write (No space left on device)"
    src = make_clip(tmp_path / "a.mkv", frames_of(3), rate=10)
    with pytest.raises(OutputFileError, match="cannot be written as a video"):
        transcode(src, tmp_path / "a.webm")  # WebM holds no H.264
