"""Reading and writing photographs for restoration: any mode in, atomic writes out."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from ruig.errors import InputFileError

PHOTO_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")


@contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield a temporary name beside ``path``; rename it to ``path`` when the block succeeds,
    delete it when the block fails, so no half-written file is ever left under ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def read_photo(path: Path) -> tuple[np.ndarray, int]:
    """(H, W, 3) float32 sRGB in [0, 1] and the bit depth (8 or 16) of a photograph.

    EXIF orientation is applied; grey, RGBA (alpha dropped), palette and 16-bit images
    are converted. Corrupt, truncated or non-image files raise :class:`InputFileError`.
    """
    try:
        with Image.open(path) as im:
            im.load()
            im = ImageOps.exif_transpose(im)
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im, dtype=np.float32) / 65535.0
                return np.repeat(arr[..., None], 3, axis=2), 16
            if im.mode in ("RGB;16", "RGBA;16") or (im.mode == "RGB" and im.info.get("bits") == 16):
                return np.asarray(im, dtype=np.float32)[..., :3] / 65535.0, 16
            return np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0, 8
    except FileNotFoundError:
        raise InputFileError(path, "no such file") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise InputFileError(path, f"not a readable image ({err.__class__.__name__}: {err})") from None


def write_photo(path: Path, rgb: np.ndarray) -> None:
    """Write (H, W, 3) float in [0, 1] as 8 bits atomically (temporary name, then rename).

    16-bit inputs are restored at full precision but written with 8 bits (Pillow writes no
    16-bit RGB PNG).
    """
    write_image(path, (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8))


def write_image(path: Path, array: np.ndarray) -> None:
    """Write a (H, W, 3) uint8 array atomically, format from the suffix (JPEG quality 95)."""
    path = Path(path)
    fmt = {".jpg": "JPEG", ".jpeg": "JPEG", ".png": "PNG", ".tif": "TIFF", ".tiff": "TIFF", ".bmp": "BMP",
           ".webp": "WEBP"}.get(path.suffix.lower(), "PNG")
    with atomic_output(path) as tmp:
        Image.fromarray(array).save(tmp, format=fmt, **({"quality": 95} if fmt == "JPEG" else {}))
