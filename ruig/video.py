"""Restoring video files: decoding and encoding (PyAV, FFmpeg's libraries), the restorer's
transforms smoothed over time, and the frames restored by the affine restorer's 8-bit kernel.

A video keeps its frame rate, frame timestamps, frame count, resolution, rotation and audio
(the audio packets are copied, not re-encoded); the video is encoded as H.264 (libx264) at a
constant quality (``crf``). The output is written under a temporary name beside the final
one and renamed when complete (:func:`ruig.io.atomic_output`), so an interrupted or failed
run never leaves a half-written file under the final name.

Temporal stability. Each frame's own transforms would follow every fish that crosses the
frame and the encoder's noise, and the colours would flicker. :class:`TemporalSmoother`
averages the transforms of neighbouring frames with Gaussian weights (``smooth_s`` seconds,
centred: it looks ahead by buffering frames) and restarts at scene cuts, detected from a
thumbnail of each frame (:func:`is_cut`). The smoothing, cut detection and the pipeline are
written by hand: neither PyAV nor torch has them.

Speed: three threads, so that decoding, the network and encoding overlap on two cores: the
decoder (PyAV releases the GIL while FFmpeg decodes and converts), the main thread (the
network at its working resolution, and the 8-bit kernel, which releases the GIL), and the
encoder. ``network_every`` runs the network on every n-th frame only; the smoother
interpolates between them. With ``smooth_s=0.5`` the window (2 sigmas each side: 2 s in all)
holds ``rate / 2`` network runs at ``network_every=4`` (ruig-restore's default; 12 at 24
frames/s). On the clips of ``scripts/video_stability.py`` its outputs are within 53-64 dB
PSNR of those of the network on every frame (1 level of 255 is 48 dB), with the same flicker.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Callable, Iterator

import torch
import torch.nn.functional as F

from ruig.errors import InputFileError, InvalidParameterError, OutputFileError, RUIGError
from ruig.nn.affine import u8_to_tensor

#: Video containers that ruig-restore opens (what FFmpeg decodes and can write H.264 into).
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".flv", ".m4v")

#: Containers that cannot store B-frames' reordered timestamps (AVI keeps none, FLV no negative
#: decoding times): encoded without B-frames, so that every frame keeps its timestamp.
NO_REORDER_SUFFIXES = (".avi", ".flv")

#: Thumbnail of each frame for cut detection: (rows, columns), area averages.
THUMB = (9, 16)


def _av():
    try:
        import av
    except ImportError as err:  # pragma: no cover - av is a dependency
        raise RUIGError(f"video needs PyAV (pip install av): {err}") from None
    return av


@dataclass
class VideoInfo:
    """What a video file holds (:func:`probe`)."""

    path: Path
    width: int
    height: int
    rate: Fraction          # frames per second (the stream's average rate)
    frames: int             # frame count the container states, or an estimate from the duration; 0: unknown
    rotation: float         # display rotation in degrees (metadata; the frames are stored unrotated)
    audio: bool
    codec: str


def _problem(err: Exception) -> str:
    """FFmpeg's own words for an error (its message repeats the errno and the file name)."""
    return getattr(err, "strerror", None) or str(err) or err.__class__.__name__


def _open(path: Path):
    av = _av()
    try:
        container = av.open(str(path))
    except (av.FFmpegError, OSError, UnicodeDecodeError) as err:
        raise InputFileError(path, f"not a readable video ({_problem(err)})") from None
    if not container.streams.video:
        container.close()
        raise InputFileError(path, "has no video stream")
    return container


def decoded_frames(path: Path) -> Iterator:
    """The frames of a video file as (H, W, 3) uint8 RGB arrays, in order, converted from the
    stream's own colour range as :func:`transcode` converts them; :class:`InputFileError` for
    a file FFmpeg cannot open or read to the end."""
    av = _av()
    path = Path(path)
    index = 0
    with _open(path) as container:
        try:
            for frame in container.decode(container.streams.video[0]):
                yield frame.to_ndarray(format="rgb24", src_color_range=frame.color_range)
                index += 1
        except av.FFmpegError as err:
            raise InputFileError(path, f"stops being readable after frame {index} ({_problem(err)})") from None


def probe(path: Path) -> VideoInfo:
    """Size, rate, frame count, rotation and audio of a video file; :class:`InputFileError`
    for a file FFmpeg cannot open or one without a video stream."""
    path = Path(path)
    with _open(path) as container:
        stream = container.streams.video[0]
        rate = stream.average_rate or stream.guessed_rate or Fraction(25)
        frames = stream.frames
        if not frames and stream.duration and stream.time_base:
            frames = round(float(stream.duration * stream.time_base * rate))
        elif not frames and container.duration:
            frames = round(container.duration / 1e6 * float(rate))
        rotation = 0.0
        try:
            for frame in container.decode(stream):
                rotation = float(frame.rotation or 0)
                break
        except _av().FFmpegError as err:
            raise InputFileError(path, f"its first frame is not decodable ({_problem(err)})") from None
        if not stream.codec_context.width or not stream.codec_context.height:
            raise InputFileError(path, "its video stream states no frame size")
        return VideoInfo(path, stream.codec_context.width, stream.codec_context.height, Fraction(rate), int(frames or 0),
                         rotation, bool(container.streams.audio), stream.codec_context.name)


# ----------------------------------------------------------------------------- smoothing
def thumbnail(rgb) -> torch.Tensor:
    """(H, W, 3) uint8 frame -> its (3, 9, 16) thumbnail in [0, 1]: area averages of every 4th
    pixel of every 4th row (a sixteenth of the pixels: under 1 ms at 1280x720)."""
    step = 4 if min(rgb.shape[:2]) >= 4 * max(THUMB) else 1
    x = torch.from_numpy(rgb[::step, ::step]).permute(2, 0, 1)[None].float().div_(255)
    return F.adaptive_avg_pool2d(x, THUMB)[0]


def is_cut(previous: torch.Tensor, current: torch.Tensor, threshold: float) -> bool:
    """A scene cut between two thumbnails: their mean absolute difference (sRGB, 0-1) over
    ``threshold``. A camera that pans or a fish that crosses changes a few cells; a cut
    changes most of them."""
    return float((previous - current).abs().mean()) > threshold


@dataclass
class _Entry:
    index: int
    frame: object
    coeffs: torch.Tensor | None
    segment: int


@dataclass
class TemporalSmoother:
    """Gaussian-weighted averages of per-frame transforms over ``sigma_frames`` frames each side
    (truncated at 2 sigma), within a segment between scene cuts.

    :meth:`push` takes frames in order, each with its transforms or None (frames the network
    skipped: at most ``gap - 1`` in a row), and returns the frames whose window is complete,
    each with its smoothed transforms; :meth:`flush` returns the rest at the end of the video.
    A frame is held back at most ``radius`` frames (the look-ahead): 2 sigmas, and at least
    ``gap - 1`` so that every window holds a frame that the network ran on."""

    sigma_frames: float
    gap: int = 1
    radius: int = field(init=False)
    _buffer: deque = field(default_factory=deque, init=False)
    _segment: int = field(default=0, init=False)
    _next_out: int = field(default=0, init=False)

    def __post_init__(self):
        if not self.sigma_frames >= 0 or self.gap < 1:
            raise InvalidParameterError(f"smoothing needs sigma_frames >= 0 and gap >= 1, got {self.sigma_frames}, {self.gap}")
        self.radius = max(int(math.ceil(2 * self.sigma_frames)), self.gap - 1)

    def push(self, index: int, frame, coeffs: torch.Tensor | None, cut: bool = False) -> list:
        """Add frame ``index`` (the next one in order); ``cut``: a new scene starts with it."""
        if self._buffer and index != self._buffer[-1].index + 1:
            raise InvalidParameterError(f"frames must come in order: got {index} after {self._buffer[-1].index}")
        if cut:
            self._segment += 1
        self._buffer.append(_Entry(index, frame, coeffs, self._segment))
        ready = []
        while self._buffer:
            head, last = self._head(), self._buffer[-1]
            if last.index - head.index < self.radius and last.segment == head.segment:
                break  # its window is not complete yet
            ready.append(self._emit(head))
        return ready

    def flush(self) -> list:
        """The frames still held back, at the end of the video."""
        ready = []
        while self._buffer and self._next_out <= self._buffer[-1].index:
            ready.append(self._emit(self._head()))
        self._buffer.clear()
        return ready

    def _head(self) -> _Entry:
        return self._buffer[self._next_out - self._buffer[0].index]

    def _emit(self, head: _Entry):
        total, weight = None, 0.0
        for e in self._buffer:
            if e.segment != head.segment or e.coeffs is None or abs(e.index - head.index) > self.radius:
                continue
            d = e.index - head.index
            w = math.exp(-0.5 * (d / self.sigma_frames) ** 2) if self.sigma_frames > 0 else float(d == 0)
            if w == 0.0:
                continue
            total = e.coeffs * w if total is None else total + e.coeffs * w
            weight += w
        if total is None:  # no frame of the window was run through the network: the nearest one
            near = min((e for e in self._buffer if e.segment == head.segment and e.coeffs is not None),
                       key=lambda e: abs(e.index - head.index), default=None)
            if near is None:
                raise RuntimeError(f"frame {head.index}: no transforms in its segment")
            total, weight = near.coeffs, 1.0
        self._next_out += 1
        # Entries that no later frame's window reaches are dropped (their transforms kept only
        # while in reach).
        while self._buffer and self._buffer[0].index < self._next_out - self.radius:
            self._buffer.popleft()
        return head.index, head.frame, total / weight


# ----------------------------------------------------------------------------- pipeline
@dataclass
class VideoResult:
    frames: int
    seconds: float
    info: VideoInfo

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


_END = object()


class _Worker(threading.Thread):
    """A thread that runs ``fn``, keeps its exception for the caller and, on one, sets
    ``stop`` so that the other threads stop waiting for it."""

    def __init__(self, fn: Callable[[], None], name: str, stop: threading.Event):
        super().__init__(name=name, daemon=True)
        self.fn, self.error, self.stop = fn, None, stop

    def run(self):
        try:
            self.fn()
        except BaseException as err:  # handed to the main thread
            self.error = err
            self.stop.set()


def _put(q: queue.Queue, item, stop: threading.Event) -> bool:
    while not stop.is_set():
        try:
            q.put(item, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def _get(q: queue.Queue, stop: threading.Event):
    while True:
        try:
            return q.get(timeout=0.1)
        except queue.Empty:
            if stop.is_set():
                return _END


def _output_stream(out, info: VideoInfo, in_stream, crf: float, preset: str, codec: str):
    stream = out.add_stream(codec, rate=info.rate)
    stream.width, stream.height = info.width, info.height
    odd = info.width % 2 or info.height % 2
    stream.pix_fmt = "yuv444p" if odd else "yuv420p"  # 4:2:0 needs even sides
    stream.time_base = in_stream.time_base
    stream.codec_context.time_base = in_stream.time_base
    if codec == "libx264":
        stream.options = {"crf": f"{crf:g}", "preset": preset}
        if Path(out.name).suffix.lower() in NO_REORDER_SUFFIXES:
            stream.options["bf"] = "0"
    stream.codec_context.color_range = 1  # limited (MPEG) range, BT.601 matrix: what reformat writes
    stream.codec_context.colorspace = 6   # SMPTE 170M (BT.601)
    if info.rotation:
        stream.set_display_rotation(info.rotation)
    return stream


def transcode(src: Path, dst: Path, transform: Callable[[Iterator], Iterator] | None = None, *, crf: float = 18,
              preset: str = "veryfast", codec: str = "libx264", progress: Callable[[int], None] | None = None,
              queue_size: int = 8, info: VideoInfo | None = None) -> VideoResult:
    """Decode ``src``, pass its frames through ``transform`` and encode them into ``dst``.

    ``transform`` maps an iterator of (index, (H, W, 3) uint8 RGB) to one of (index, uint8 RGB)
    in the same order, one output per input (None: frames unchanged, for benchmarks).
    ``progress(n)`` is called with the count of frames written. Audio packets are copied.
    ``dst`` is written as given (callers write through :func:`ruig.io.atomic_output`).
    ``info``: ``probe(src)`` where the caller has it already (probing decodes a frame)."""
    av = _av()
    src, dst = Path(src), Path(dst)
    info = probe(src) if info is None else info
    stop = threading.Event()
    decoded: queue.Queue = queue.Queue(queue_size)
    restored: queue.Queue = queue.Queue(queue_size)
    audio_packets: queue.Queue = queue.Queue()
    pts_of: dict[int, int | None] = {}  # frame index -> its timestamp, in the input stream's time base
    counts = {"decoded": 0, "written": 0}
    start = time.perf_counter()
    container = _open(src)
    try:
        vin = container.streams.video[0]
        vin.thread_type = "AUTO"
        ain = container.streams.audio[0] if container.streams.audio else None
        try:
            out = av.open(str(dst), mode="w", format=_format_for(dst))
        except (av.FFmpegError, OSError) as err:
            raise _write_error(dst, err) from None
        with out:
            try:
                vout = _output_stream(out, info, vin, crf, preset, codec)
                aout = out.add_stream_from_template(ain) if ain is not None else None
            except (av.FFmpegError, ValueError) as err:  # a container that cannot hold the codec
                raise _write_error(dst, err) from None

            def decode():
                index = 0
                try:
                    streams = (vin,) if ain is None else (vin, ain)
                    for packet in container.demux(*streams):
                        if stop.is_set():
                            return
                        if packet.stream is ain:
                            if packet.dts is not None:
                                audio_packets.put(packet)
                            continue
                        for frame in packet.decode():
                            rgb = frame.to_ndarray(format="rgb24", src_color_range=frame.color_range)
                            pts_of[index] = frame.pts
                            if not _put(decoded, (index, rgb), stop):
                                return
                            index += 1
                            counts["decoded"] = index
                except av.FFmpegError as err:
                    raise InputFileError(src, f"stops being readable after frame {index} ({_problem(err)})") from None
                finally:
                    _put(decoded, _END, stop)

            def frames_in():
                while True:
                    item = _get(decoded, stop)
                    if item is _END:
                        return
                    yield item

            def encode():
                try:
                    encode_frames()
                except (av.FFmpegError, OSError) as err:
                    raise _write_error(dst, err) from None

            def encode_frames():
                ticks_per_frame = 1 / (info.rate * vin.time_base) if vin.time_base else None
                while True:
                    item = _get(restored, stop)
                    if item is _END:
                        break
                    index, rgb = item
                    frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
                    frame = frame.reformat(format=vout.pix_fmt, dst_colorspace="ITU601", dst_color_range="MPEG")
                    pts = pts_of.pop(index, None)
                    if pts is None and ticks_per_frame is not None:  # a container without timestamps
                        pts = round(index * ticks_per_frame)
                    frame.pts, frame.time_base = pts, vin.time_base
                    for packet in vout.encode(frame):
                        out.mux(packet)
                    _mux_audio(out, aout, audio_packets)
                    counts["written"] += 1
                    if progress is not None:
                        progress(counts["written"])
                if stop.is_set():
                    return
                for packet in vout.encode(None):
                    out.mux(packet)
                _mux_audio(out, aout, audio_packets)

            workers = [_Worker(decode, "ruig-decode", stop), _Worker(encode, "ruig-encode", stop)]
            for w in workers:
                w.start()
            try:
                stream = frames_in() if transform is None else transform(frames_in())
                for item in stream:
                    if not _put(restored, item, stop):
                        break
                _put(restored, _END, stop)
                workers[1].join()
            except BaseException:
                stop.set()
                raise
            finally:
                if workers[0].error is not None or workers[1].error is not None:
                    stop.set()
                for w in workers:
                    w.join()
            for w in workers:
                if w.error is not None:
                    raise w.error
            n = counts["decoded"]
            if info.frames and n < info.frames - max(2, info.frames // 50):
                raise InputFileError(src, f"ends after {n} of the {info.frames} frames its header states (truncated?)")
            if n == 0:
                raise InputFileError(src, "has no decodable frame")
    finally:
        container.close()
    return VideoResult(counts["written"], time.perf_counter() - start, info)


def _write_error(dst: Path, err: Exception) -> OutputFileError:
    """A failed write of a video: the disk's error (full, read-only) as for photographs, or
    FFmpeg's own words."""
    from ruig.io import output_error

    if isinstance(err, OSError) and err.errno is not None and err.errno > 0:
        return output_error(dst, err)
    return OutputFileError(dst, f"cannot be written as a video ({_problem(err)})")


def _mux_audio(out, aout, packets: queue.Queue) -> None:
    if aout is None:
        return
    while True:
        try:
            packet = packets.get_nowait()
        except queue.Empty:
            return
        packet.stream = aout
        out.mux(packet)


def _format_for(path: Path) -> str | None:
    """FFmpeg's muxer for a suffix that its own guess gets wrong; None: FFmpeg guesses."""
    return {".flv": "flv", ".m4v": "mp4"}.get(path.suffix.lower())


# ----------------------------------------------------------------------------- restoring
def restored_frames(restorer, frames: Iterator, *, rate: float, smooth_s: float = 0.5, network_every: int = 1,
                    cut_threshold: float = 0.15) -> Iterator:
    """(index, uint8 RGB) frames -> (index, restored uint8 RGB), with the transforms of the
    affine restorer ``restorer`` (:class:`ruig.nn.AffineRestorer`) smoothed over ``smooth_s``
    seconds (the Gaussian's sigma; 0: each frame's own) and restarted at scene cuts; the
    network runs on every ``network_every``-th frame of a segment (and on its first)."""
    if network_every < 1:
        raise InvalidParameterError(f"network_every must be >= 1, got {network_every}")
    if not smooth_s >= 0:
        raise InvalidParameterError(f"smooth_s must be >= 0 seconds, got {smooth_s}")
    smoother = TemporalSmoother(sigma_frames=smooth_s * rate, gap=network_every)
    device = next(restorer.parameters()).device
    previous, since_run = None, 0
    with torch.no_grad():
        for index, rgb in frames:
            thumb = thumbnail(rgb)
            cut = previous is not None and is_cut(previous, thumb, cut_threshold)
            previous = thumb
            coeffs = None
            if cut or since_run % network_every == 0:  # only these frames are converted to float
                coeffs = restorer.coefficients(u8_to_tensor(rgb).to(device))[0].cpu()
                since_run = 0
            since_run += 1
            for i, frame, c in smoother.push(index, rgb, coeffs, cut=cut):
                yield i, restorer.restore_u8(frame, coeffs=c)
        for i, frame, c in smoother.flush():
            yield i, restorer.restore_u8(frame, coeffs=c)
