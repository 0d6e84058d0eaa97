"""Checkpoint-based restoration: sizes, tiling, EXIF, folders, bad input, nothing overwritten."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from ruig.errors import InputFileError
from ruig.io import read_photo
from ruig.lit import load_restorer
from ruig.lit.inference import restore_tensor

from conftest import run_cli

EXE = str(Path(sys.executable).parent / "ruig-restore")


def run(*args):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=180)


def photo(path, h=57, w=71, mode="RGB"):
    rng = np.random.default_rng(0)
    arr = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    Image.fromarray(arr).convert(mode).save(path)
    return arr


@pytest.mark.slow
def test_odd_size_round_trip(smoke_ckpt):
    model = load_restorer(smoke_ckpt)
    x = torch.rand(3, 257, 311)
    y = restore_tensor(model, x)
    assert y.shape == x.shape and 0 <= float(y.min()) and float(y.max()) <= 1
    assert not y.requires_grad  # inference keeps no autograd graph
    tiny = restore_tensor(model, torch.rand(3, 5, 9))  # smaller than the downsample factor
    assert tiny.shape == (3, 5, 9)


def test_tiled_equals_untiled(smoke_ckpt):
    model = load_restorer(smoke_ckpt)
    x = torch.rand(3, 300, 420, generator=torch.Generator().manual_seed(0))
    whole = restore_tensor(model, x, tile=4096)
    tiled = restore_tensor(model, x, tile=128, overlap=32, tiles_per_batch=3)
    assert float((whole - tiled).abs().max()) < 2e-3
    assert float((whole - tiled).abs().mean()) < 1e-4


@pytest.mark.slow
def test_folder_run_exif_modes_bad_files_and_resume(tmp_path, smoke_ckpt):
    src, out = tmp_path / "in", tmp_path / "out"
    (src / "sub").mkdir(parents=True)
    photo(src / "a.png")
    photo(src / "grey.png", mode="L")
    photo(src / "rgba.png", mode="RGBA")
    photo(src / "sub" / "deep.jpg", h=64, w=96)
    im = Image.fromarray(np.zeros((40, 80, 3), np.uint8))
    exif = im.getexif()
    exif[0x0112] = 6
    im.save(src / "rotated.jpg", exif=exif)
    Image.fromarray(np.full((30, 20), 30000, np.uint16)).save(src / "sixteen.png")
    (src / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0 truncated")
    (src / "bomb.png").write_bytes(_bomb_png(40000, 40000))  # 100 bytes that claim 1.6 gigapixels
    before = {p: p.read_bytes() for p in src.rglob("*") if p.is_file()}

    res = run(f"ckpt_path={smoke_ckpt}", f"input={src}", f"output={out}", "recursive=true")
    assert res.returncode == 1 and "broken.jpg: not a readable image" in res.stderr
    assert "bomb.png: refused: too many pixels to decode safely" in res.stderr and "Traceback" not in res.stderr
    assert "restored 6, kept 0 existing, failed 2 of 8" in res.stdout
    assert Image.open(out / "rotated.jpg").size == (40, 80)  # EXIF rotation applied: upright
    assert Image.open(out / "a.png").size == (71, 57) and (out / "sub" / "deep.jpg").is_file()
    assert Image.open(out / "sixteen.png").size == (20, 30)
    assert {p: p.read_bytes() for p in src.rglob("*") if p.is_file()} == before  # inputs untouched
    assert not list(out.rglob(".*.tmp"))

    kept = (out / "a.png").read_bytes()
    (out / "grey.png").unlink()
    res = run_cli("ruig-restore", f"ckpt_path={smoke_ckpt}", f"input={src}", f"output={out}", "recursive=true")
    assert "restored 1, kept 5 existing" in res.stdout and (out / "a.png").read_bytes() == kept


def _bomb_png(w: int, h: int) -> bytes:
    """A valid PNG header claiming w x h pixels, with almost no data (a decompression bomb's
    first bytes: Pillow refuses it at open)."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("case", ["same_folder", "empty", "missing_ckpt", "corrupt_ckpt", "other_ckpt", "no_tiles",
                                  "wide_overlap"] + ([] if torch.cuda.is_available() else ["no_cuda"]))
def test_bad_input_one_line_errors(tmp_path, smoke_ckpt, case):
    src = tmp_path / "in"
    src.mkdir()
    photo(src / "a.png")
    ckpt, out, message, extra = smoke_ckpt, tmp_path / "out", "", []
    if case == "no_tiles":
        extra, message = ["tiles_per_batch=0"], "tiles_per_batch must be >= 1, got 0"
    elif case == "wide_overlap":
        extra, message = ["tile=64", "overlap=40"], "overlap must be in [0, tile/2), got 40 for tile 64"
    elif case == "no_cuda":
        extra, message = ["device=cuda"], "device=cuda but this PyTorch sees no CUDA device"
    elif case == "same_folder":
        out, message = src, "output folder equals the input folder"
    elif case == "empty":
        src = tmp_path / "empty"
        src.mkdir()
        message = "empty: no images or videos found"
    elif case == "missing_ckpt":
        ckpt, message = tmp_path / "nope.ckpt", "nope.ckpt: no such checkpoint file"
    elif case == "corrupt_ckpt":
        ckpt = tmp_path / "bad.ckpt"
        ckpt.write_bytes(smoke_ckpt.read_bytes()[:5000])
        message = "bad.ckpt: corrupt or not a PyTorch checkpoint"
    elif case == "other_ckpt":
        ckpt = tmp_path / "other.ckpt"
        torch.save({"state_dict": {"w": torch.zeros(2)}, "epoch": 1}, ckpt)
        message = "other.ckpt: not a RUIG restoration checkpoint"
    res = run_cli("ruig-restore", f"ckpt_path={ckpt}", f"input={src}", f"output={out}", *extra)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert (src / "a.png").exists() or case == "empty"
    assert not (tmp_path / "out").exists() or case == "same_folder"


def test_read_photo_16bit_precision(tmp_path):
    Image.fromarray(np.full((4, 4), 1000, np.uint16)).save(tmp_path / "d.png")
    rgb, bits = read_photo(tmp_path / "d.png")
    assert bits == 16 and rgb[0, 0, 0] == pytest.approx(1000 / 65535)
    with pytest.raises(InputFileError, match="no such file"):
        read_photo(tmp_path / "nothing.png")


def _rgb16(h=6, w=7):
    levels = np.arange(h * w * 3, dtype=np.uint32).reshape(h, w, 3) * 1499 % 65536
    return levels.astype(np.uint16)  # neighbouring values differ in the low byte


def test_16bit_colour_png_and_tiff_keep_16_bits(tmp_path):
    import cv2
    import tifffile

    from ruig.io import write_photo

    levels = _rgb16()
    cv2.imwrite(str(tmp_path / "a.png"), levels[..., ::-1])  # another writer's 16-bit PNG (BGR order)
    tifffile.imwrite(tmp_path / "a.tif", levels, photometric="rgb")
    tifffile.imwrite(tmp_path / "p.tif", np.moveaxis(levels, -1, 0), photometric="rgb", planarconfig="separate")
    for name in ("a.png", "a.tif", "p.tif"):
        rgb, bits = read_photo(tmp_path / name)
        assert bits == 16 and rgb.shape == (6, 7, 3), name
        np.testing.assert_array_equal(np.round(rgb * 65535).astype(np.uint16), levels)
    for name in ("b.png", "b.tif"):  # and what we write reads back exactly, by us and by OpenCV
        write_photo(tmp_path / name, levels / 65535.0, bits=16)
        np.testing.assert_array_equal(np.round(read_photo(tmp_path / name)[0] * 65535).astype(np.uint16), levels)
        np.testing.assert_array_equal(cv2.imread(str(tmp_path / name), cv2.IMREAD_UNCHANGED)[..., ::-1], levels)
    write_photo(tmp_path / "c.jpg", levels / 65535.0, bits=16)  # JPEG holds 8 bits
    assert read_photo(tmp_path / "c.jpg")[1] == 8


def test_16bit_orientation_matches_pillow_for_every_exif_value():
    from ruig.io import _orient

    base = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    ops = {2: Image.Transpose.FLIP_LEFT_RIGHT, 3: Image.Transpose.ROTATE_180, 4: Image.Transpose.FLIP_TOP_BOTTOM,
           5: Image.Transpose.TRANSPOSE, 6: Image.Transpose.ROTATE_270, 7: Image.Transpose.TRANSVERSE,
           8: Image.Transpose.ROTATE_90}
    for orientation, op in ops.items():
        np.testing.assert_array_equal(_orient(base, orientation), np.asarray(Image.fromarray(base).transpose(op)))
    np.testing.assert_array_equal(_orient(base, 1), base)


def test_restore_writes_16bit_output_for_16bit_input(tmp_path, smoke_ckpt):
    import cv2

    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    cv2.imwrite(str(src / "deep.png"), _rgb16(40, 52)[..., ::-1])
    Image.fromarray(np.full((40, 52, 3), 90, np.uint8)).save(src / "plain.png")
    res = run_cli("ruig-restore", f"ckpt_path={smoke_ckpt}", f"input={src}", f"output={out}")
    assert res.returncode == 0, res.stderr
    deep = cv2.imread(str(out / "deep.png"), cv2.IMREAD_UNCHANGED)
    assert deep.dtype == np.uint16 and deep.shape == (40, 52, 3)
    assert len(np.unique(deep % 256)) > 16  # the low byte carries information, not a copy of the high byte
    assert np.asarray(Image.open(out / "plain.png")).dtype == np.uint8
