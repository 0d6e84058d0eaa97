"""Reading and writing photographs for restoration: any mode in, atomic writes out."""

from __future__ import annotations

import errno
import os
import struct
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from ruig.errors import InputFileError, OutputFileError, RUIGError

PHOTO_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid > 0  # someone else's process (or a number no process can have)
    return True


def remove_stale_temporaries(path: Path) -> None:
    """Remove temporaries of ``path`` (``.{name}.{pid}.*.tmp`` beside it, or ``.tmp{suffix}``) whose writer is gone
    (a ``kill -9`` mid-write); those of a running writer stay. Names are compared literally,
    and a link is removed itself, never followed."""
    prefix = f".{path.name}."
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return
    for entry in entries:
        if not (entry.name.startswith(prefix) and entry.name.endswith((".tmp", ".tmp" + path.suffix))):
            continue
        pid = entry.name[len(prefix):].split(".", 1)[0]
        if pid.isdigit() and not _process_alive(int(pid)):
            try:
                os.unlink(entry.path)
            except OSError:
                pass


def _read_umask() -> int:
    mask = os.umask(0o022)  # the only way to read it is to set it: done once, at import
    os.umask(mask)
    return mask


#: The process's umask, for the permissions of atomic outputs (read once: setting it to read
#: it in every write would race with other threads creating files).
_UMASK = _read_umask()


@contextmanager
def atomic_output(path: Path, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary name beside ``path``; rename it to ``path`` when the block succeeds,
    delete it when the block fails, so no half-written file is ever left under ``path``.
    ``keep_suffix``: the temporary ends with ``path``'s suffix too (for writers that choose
    the format from the name, as FFmpeg does).

    The temporary is created exclusively (``tempfile.mkstemp``: a new regular file, never an
    existing name or a link planted there) and given the permissions a plain ``open`` would
    give; temporaries of earlier writers that were killed are removed first. A failure to
    remove the temporary never hides the error that made the block fail."""
    import tempfile

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.",
                                    suffix=".tmp" + (path.suffix if keep_suffix else ""), dir=path.parent)
    except OSError as err:
        raise output_error(path, err) from None
    tmp = Path(name)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)
        finally:
            os.close(fd)
        yield tmp
        os.replace(tmp, path)
    except OSError as err:
        if err.errno in _WRITE_ERRNOS and not isinstance(err, RUIGError):
            raise output_error(path, err) from None
        raise
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass


#: Errors of writing (not of the writer's own logic) that become one line naming the file.
_WRITE_ERRNOS = (errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EFBIG, errno.ENOTDIR,
                 errno.EISDIR, errno.EEXIST, errno.ENAMETOOLONG)


def output_error(path: Path, err: OSError) -> OutputFileError:
    """The one-line error of a failed write of ``path``."""
    return OutputFileError(path, f"cannot write ({err.strerror or err.__class__.__name__})")


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text)


#: Pillow rawmodes of 16-bit colour data, which Pillow itself decodes to 8 bits.
_RGB16_RAWMODES = ("RGB;16B", "RGB;16L", "RGB;16N", "RGBA;16B", "RGBA;16L", "RGBA;16N", "RGBX;16B", "RGBX;16L")


def _orient(arr: np.ndarray, orientation: int) -> np.ndarray:
    """Apply an EXIF orientation (1-8) to an (H, W, C) array, as ImageOps.exif_transpose does."""
    ops = {2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 4: lambda a: a[::-1],
           5: lambda a: a.transpose(1, 0, 2), 6: lambda a: np.rot90(a, -1), 7: lambda a: a.transpose(1, 0, 2)[::-1, ::-1],
           8: lambda a: np.rot90(a, 1)}
    return np.ascontiguousarray(ops[orientation](arr)) if orientation in ops else arr


def _read_rgb16(path: Path, im: Image.Image) -> np.ndarray:
    """16-bit colour data Pillow cannot hold: TIFF through tifffile, PNG through OpenCV.
    Returns (H, W, 3) uint16 in the file's orientation."""
    if im.format == "TIFF":
        import tifffile

        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            arr = page.asarray()
            if page.planarconfig == tifffile.PLANARCONFIG.SEPARATE and arr.ndim == 3:
                arr = np.moveaxis(arr, 0, -1)  # (C, H, W) planes -> (H, W, C)
    else:
        try:
            import cv2
        except ImportError:
            raise InputFileError(path, "16-bit colour PNG needs OpenCV to be read at full precision "
                                       "(pip install 'ruig[io16]'), or convert it to 16-bit TIFF") from None
        arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_IGNORE_ORIENTATION)
        if arr is None:
            raise InputFileError(path, "not a readable 16-bit PNG")
        arr = arr[..., 2::-1] if arr.ndim == 3 else arr  # BGR(A) -> RGB
    if arr.ndim != 3 or arr.shape[-1] < 3 or arr.dtype != np.uint16:
        raise InputFileError(path, f"unexpected 16-bit layout {arr.shape} {arr.dtype}")
    return arr[..., :3]


def read_photo(path: Path) -> tuple[np.ndarray, int]:
    """(H, W, 3) float32 sRGB in [0, 1] and the bit depth (8 or 16) of a photograph.

    EXIF orientation is applied; grey, RGBA (alpha dropped), palette and 16-bit images
    are converted. 16-bit colour images keep their 16 bits (TIFF via tifffile, PNG via
    OpenCV, where Pillow would keep only the high byte). Corrupt, truncated or non-image
    files raise :class:`InputFileError`.
    """
    try:
        with Image.open(path) as im:
            args = im.tile[0].args if im.tile else None  # a rawmode, or a tuple that starts with one
            rawmode = args[0] if isinstance(args, tuple) else args
            bits = im.tag_v2.get(258, 8) if im.format == "TIFF" else 8  # BitsPerSample: planar files too
            tiff16 = im.mode in ("RGB", "RGBA", "RGBX") and 16 in (bits if isinstance(bits, tuple) else (bits,))
            if rawmode in _RGB16_RAWMODES or tiff16:
                orientation = im.getexif().get(0x0112, 1)
                im.load()  # the same corrupt-file check as the 8-bit path
                arr = _read_rgb16(Path(path), im)
                return _orient(arr, orientation).astype(np.float32) / 65535.0, 16
            im.load()
            im = ImageOps.exif_transpose(im)
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im, dtype=np.float32) / 65535.0
                return np.repeat(arr[..., None], 3, axis=2), 16
            return np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0, 8
    except FileNotFoundError:
        raise InputFileError(path, "no such file") from None
    except Image.DecompressionBombError as err:  # a small file that decodes to billions of pixels
        raise InputFileError(path, f"refused: too many pixels to decode safely ({err})") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise InputFileError(path, f"not a readable image ({err.__class__.__name__}: {err})") from None


#: Suffixes written with 16 bits per channel when the input had 16.
SIXTEEN_BIT_SUFFIXES = (".png", ".tif", ".tiff")


def write_photo(path: Path, rgb: np.ndarray, bits: int = 8) -> None:
    """Write (H, W, 3) float in [0, 1] atomically (temporary name, then rename), with 8 bits
    or, for ``bits=16`` and a PNG or TIFF name, 16 bits per channel."""
    path = Path(path)
    if bits == 16 and path.suffix.lower() in SIXTEEN_BIT_SUFFIXES:
        levels = (np.clip(rgb, 0, 1) * 65535 + 0.5).astype(np.uint16)
        with atomic_output(path) as tmp:
            if path.suffix.lower() == ".png":
                tmp.write_bytes(png16_bytes(levels))
            else:
                import tifffile

                tifffile.imwrite(tmp, levels, photometric="rgb", compression="zlib")
        return
    write_image(path, (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8))


def png16_bytes(levels: np.ndarray) -> bytes:
    """A 16-bit RGB PNG of (H, W, 3) uint16 levels.

    Written here because Pillow writes no 16-bit colour PNG and OpenCV, which does, is an
    optional extra (16-bit grey PNGs are read without it and restored in colour). Rows use
    PNG's "Up" filter (the difference to the row above, which compresses photographs well
    and is one numpy subtraction), zlib-compressed, in the chunks the PNG specification
    requires.
    """
    h, w, _ = levels.shape
    data = np.ascontiguousarray(levels, dtype=">u2").view(np.uint8).reshape(h, w * 6)
    up = data.copy()
    up[1:] -= data[:-1]  # uint8 arithmetic wraps modulo 256, as the filter is defined
    rows = np.concatenate([np.full((h, 1), 2, np.uint8), up], axis=1)  # filter type 2 = Up

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 16, 2, 0, 0, 0)  # 16 bits, truecolour, no interlace
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows.tobytes(), 6))
            + chunk(b"IEND", b""))


def write_image(path: Path, array: np.ndarray) -> None:
    """Write a (H, W, 3) uint8 array atomically, format from the suffix (JPEG quality 95)."""
    path = Path(path)
    fmt = {".jpg": "JPEG", ".jpeg": "JPEG", ".png": "PNG", ".tif": "TIFF", ".tiff": "TIFF", ".bmp": "BMP",
           ".webp": "WEBP"}.get(path.suffix.lower(), "PNG")
    with atomic_output(path) as tmp:
        Image.fromarray(array).save(tmp, format=fmt, **({"quality": 95} if fmt == "JPEG" else {}))


def label_tile(tile, text: str):
    """Write ``text`` in white on a dark band across the top of a (3, H, W) float tile in
    [0, 1] (Pillow's default font); returns a new tile. For the figures' captions."""
    import torch
    from PIL import ImageDraw, ImageFont

    arr = (tile.clamp(0, 1).permute(1, 2, 0).cpu().numpy() * 255).round().astype(np.uint8)
    im = Image.fromarray(arr)
    draw = ImageDraw.Draw(im)
    size = max(11, round(im.height / 20))  # readable on the tile at its own scale
    while True:  # smaller, down to 8 px, until the whole caption fits across the tile
        try:
            font = ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1: the fixed bitmap font
            font = ImageFont.load_default()
            break
        if size <= 8 or draw.textlength(text, font=font) <= im.width - 6:
            break
        size -= 1
    draw.rectangle([0, 0, im.width, size + 4], fill=(0, 0, 0))
    draw.text((3, 1), text, fill=(255, 255, 255), font=font)
    return torch.from_numpy(np.array(im)).permute(2, 0, 1).float() / 255
