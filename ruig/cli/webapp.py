"""``ruig-app [ckpt_path=CKPT] [port=7860]``: a local web page to try the restorer: drop a
photograph or a short clip, see it beside its restored version (a before/after slider for
photographs), download the result.

Everything runs on this machine: the page and the restorer are served from a local HTTP
server (bound to 127.0.0.1 unless ``host`` says otherwise), uploads and results live in a
temporary folder removed when the program ends, and nothing is fetched from elsewhere (the
page has no external scripts, fonts or styles). A result is what ``ruig-restore`` writes for
the same file: the same functions (:func:`ruig.cli.restore.restore_photo` and
``restore_video``) with the same defaults.

Written on the standard library's ``http.server``: a page of two image panes, a file input
and one POST endpoint needs no web framework, and none is then needed to install or to trust.
"""

from __future__ import annotations

import html
import json
import os
import shutil
import tempfile
import threading
import time
import uuid
import webbrowser
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Optional
from urllib.parse import unquote

import hydra
from hydra.core.config_store import ConfigStore

from ruig.cli.app import CONFIG_PATH, report_user_errors
from ruig.errors import InputFileError, InvalidParameterError, RUIGError


@dataclass
class AppConfig:
    """The settings of ``ruig-app`` and their defaults (``conf/app.yaml`` sets only Hydra's own)."""

    # The models the page offers, named once here (the page picks among them, never a path):
    # null: the restorer shipped in the package (ruig/weights/); a checkpoint or .safetensors
    # file: that one, then the shipped one; a folder: each checkpoint in it, then the shipped one.
    ckpt_path: Optional[str] = None
    host: str = "127.0.0.1"          # only this computer can open the page
    port: int = 7860                 # 0: any free port
    open_browser: bool = True        # open the page in the default browser
    max_upload_mb: int = 512         # larger uploads are refused with a message on the page
    queue_size: int = 8              # restores waiting at most; more are refused ("busy") until one ends
    workers: int = 1                 # restores run at once (each uses all the CPU threads it is given)
    keep_minutes: float = 30.0       # uploads and results are removed this long after they finish ...
    disk_quota_mb: int = 2048        # ... or sooner, oldest first, while they hold more than this

ConfigStore.instance().store(name="app_schema", node=AppConfig)
PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>RUIG restorer</title>
<style>
 body { font: 15px system-ui, sans-serif; margin: 24px; color: #1b2530; background: #f4f7f9; }
 h1 { font-size: 20px; margin: 0 0 4px; } p.sub { margin: 0 0 16px; color: #4a5a68; }
 #drop { border: 2px dashed #6b8aa3; border-radius: 8px; padding: 18px; background: #fff; }
 #drop.over { background: #e3f0fa; }
 .row { display: flex; gap: 12px; align-items: center; flex-wrap: wrap; margin-top: 10px; }
 button { font-size: 15px; padding: 6px 16px; }
 #error { display: none; margin-top: 12px; padding: 10px; border-radius: 6px; background: #fde8e8; color: #8a1c1c; }
 #status { color: #4a5a68; }
 #compare { position: relative; display: none; margin-top: 16px; max-width: 100%; width: fit-content; }
 #compare img { display: block; max-width: min(100%, 1100px); }
 #after { position: absolute; top: 0; left: 0; clip-path: inset(0 0 0 50%); }
 #slider { width: 100%; }
 .label { position: absolute; top: 6px; padding: 2px 8px; background: rgba(0,0,0,.55); color: #fff; font-size: 13px; }
 #videos { display: none; margin-top: 16px; gap: 12px; flex-wrap: wrap; }
 #videos video { max-width: 540px; width: 100%; }
 #download { display: none; margin-top: 12px; font-weight: 600; }
</style></head>
<body>
<h1>RUIG underwater restorer</h1>
<p class="sub">Runs on this computer; uploads and results are removed __KEEP__ after they finish, and when the app stops.</p>
<div id="drop">
 <div>Drop a photograph (png, jpg, tif, bmp, webp) or a video (mp4, mov, mkv, avi, flv, m4v) here, or choose one:</div>
 <div class="row">
  <input type="file" id="file" accept="image/*,video/*,.mkv,.flv,.avi">
  <label>Model <select id="model">__MODELS__</select></label>
  <button id="restore">Restore</button> <span id="status"></span>
 </div>
</div>
<div id="error" role="alert"></div>
<div id="compare">
 <img id="before" alt="input"><img id="after" alt="restored">
 <span class="label" style="left:6px">input</span><span class="label" style="right:6px">restored</span>
 <input type="range" id="slider" min="0" max="100" value="50" aria-label="before/after">
</div>
<div id="videos"><div><div>input</div><video id="vin" controls muted></video></div>
 <div><div>restored</div><video id="vout" controls muted></video></div></div>
<a id="download">Download the restored file</a>
<script>
const $ = (id) => document.getElementById(id);
let chosen = null;
$("file").addEventListener("change", (e) => { chosen = e.target.files[0] || null; });
const drop = $("drop");
drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (e) => { e.preventDefault(); drop.classList.remove("over");
  chosen = e.dataTransfer.files[0] || null; if (chosen) $("status").textContent = chosen.name; });
$("slider").addEventListener("input", (e) => { $("after").style.clipPath = `inset(0 0 0 ${e.target.value}%)`; });
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
$("restore").addEventListener("click", async () => {
  $("error").style.display = "none"; $("download").style.display = "none";
  $("compare").style.display = "none"; $("videos").style.display = "none";
  if (!chosen) { showError("Choose a photograph or a video first."); return; }
  $("status").textContent = "uploading " + chosen.name + " ...";
  try {
    const res = await fetch("/api/restore", { method: "POST", body: chosen,
      headers: { "X-Filename": encodeURIComponent(chosen.name), "X-Model": encodeURIComponent($("model").value) } });
    let out = await res.json();
    if (!res.ok) { showError(out.error || res.statusText); $("status").textContent = ""; return; }
    while (out.state === "queued" || out.state === "running") {
      $("status").textContent = out.state === "queued"
        ? chosen.name + ": waiting, number " + out.position + " in the queue" : "restoring " + chosen.name + " ...";
      await sleep(400);
      const poll = await fetch("/api/jobs/" + out.job);
      out = await poll.json();
      if (!poll.ok) { showError(out.error || poll.statusText); $("status").textContent = ""; return; }
    }
    if (out.state !== "done") { showError(out.error); $("status").textContent = ""; return; }
    $("status").textContent = "done: " + out.name + " (" + out.seconds.toFixed(1) + " s)";
    if (out.kind === "photo") {
      $("before").src = out.input_url; $("after").src = out.output_url; $("compare").style.display = "block";
    } else {
      $("vin").src = out.input_url; $("vout").src = out.output_url; $("videos").style.display = "flex";
    }
    const a = $("download"); a.href = out.output_url; a.download = out.name; a.style.display = "inline-block";
  } catch (err) { showError("The restorer did not answer: " + err); $("status").textContent = ""; }
});
function showError(text) { const e = $("error"); e.textContent = text; e.style.display = "block"; }
</script></body></html>
"""


#: The page's name of the restorer shipped in the package.
SHIPPED = "shipped restorer"


class Restorers:
    """The restorers the page may use, named when the app starts (:attr:`AppConfig.ckpt_path`)
    and loaded then, so that a request can only pick one of them by name: no path from the
    page reaches the loader."""

    def __init__(self, ckpt_path: str | None, warn=print):
        from ruig.lit.checkpoint import load_restorer

        paths: list[Path] = []
        if ckpt_path is not None and Path(ckpt_path).is_dir():
            paths = sorted(p for p in Path(ckpt_path).iterdir() if p.suffix in (".ckpt", ".safetensors") and p.is_file())
            if not paths:
                raise InputFileError(Path(ckpt_path), "holds no checkpoint (.ckpt) or weights (.safetensors) file")
        elif ckpt_path is not None:
            paths = [Path(ckpt_path)]
        self.models: dict[str, object] = {}
        for path in paths:
            try:
                self.models[path.name] = load_restorer(path, map_location="cpu")
            except RUIGError as err:
                if len(paths) == 1:  # the one model asked for: the app does not start
                    raise
                warn(f"ruig-app: skipped {err}")
        if paths and not self.models:
            raise InputFileError(Path(ckpt_path), "holds no readable checkpoint")
        self.models[SHIPPED] = load_restorer(None, map_location="cpu")
        self.default = next(iter(self.models))

    def names(self) -> list[str]:
        return list(self.models)

    def get(self, name: str | None):
        key = (name or "").strip() or self.default
        if key not in self.models:
            raise InvalidParameterError(f"no model named {key[:80]!r} in this app (it offers: {', '.join(self.models)})")
        return self.models[key]


@dataclass
class Job:
    """One upload: its folder, what it asked for, and where it stands."""

    id: str
    folder: Path
    name: str
    model: str
    state: str = "queued"            # queued, running, done, failed
    result: Optional[dict] = None
    error: str = ""
    finished: float = 0.0            # time.monotonic() when done or failed

    def size(self) -> int:
        return sum(f.stat().st_size for f in self.folder.rglob("*") if f.is_file()) if self.folder.is_dir() else 0


class Session:
    """Uploads and results of one running app, in a temporary folder: a bounded queue of
    restores run by ``workers`` threads, results kept ``keep_s`` seconds after they finish
    and within ``quota_bytes`` (the oldest finished go first), everything removed by
    :meth:`close`."""

    def __init__(self, restorers: Restorers, max_upload_bytes: int, queue_size: int = 8, workers: int = 1,
                 keep_s: float = 1800.0, quota_bytes: int = 2 * 2**30):
        import queue

        self.restorers, self.max_upload_bytes = restorers, max_upload_bytes
        self.keep_s, self.quota_bytes, self.queue_size = float(keep_s), int(quota_bytes), int(queue_size)
        self.folder = Path(tempfile.mkdtemp(prefix="ruig-app-"))
        self.jobs: dict[str, Job] = {}
        self.files: dict[str, Path] = {}
        self.waiting: list[str] = []   # queued job ids, first to run first
        self.uploading = 0             # uploads being received (they hold a place in the queue)
        self.lock = threading.Lock()
        self._queue: "queue.Queue[Optional[str]]" = queue.Queue()
        self._closed = threading.Event()
        self._threads = [threading.Thread(target=self._work, daemon=True, name=f"ruig-app-worker-{i}")
                         for i in range(max(1, int(workers)))]
        for t in self._threads:
            t.start()
        self._janitor = threading.Thread(target=self._sweep_forever, daemon=True, name="ruig-app-janitor")
        self._janitor.start()

    # ------------------------------------------------------------- admission
    def reserve(self, length: int) -> None:
        """Take a place for an upload of ``length`` bytes, or a one-line :class:`Busy` error:
        the queue is full, or the upload would not fit in the disk quota."""
        with self.lock:
            if len(self.waiting) + self.uploading >= self.queue_size:
                raise Busy(f"busy: {len(self.waiting) + self.uploading} restores are waiting (queue_size="
                           f"{self.queue_size}); try again when one has finished", 503)
        self.sweep(extra=length)
        with self.lock:
            if self._used() + length > self.quota_bytes:
                raise Busy(f"the app's disk quota is full ({self.quota_bytes / 2**20:.0f} MB, disk_quota_mb=...); "
                           "try again when earlier results have been removed", 507)
            self.uploading += 1

    def release(self) -> None:
        with self.lock:
            self.uploading -= 1

    def receive(self, name: str, model: str, stream, length: int) -> Job:
        """Stream an upload of ``length`` bytes to disk (``name`` checked first, the model
        named checked too) and queue its restore; a place must be :meth:`reserve`-d. On any
        failure its folder is removed."""
        from ruig.io import PHOTO_SUFFIXES
        from ruig.video import VIDEO_SUFFIXES

        name = Path(name.replace("\\", "/")).name  # no folders from the browser
        suffix = Path(name).suffix.lower()
        if not name or suffix not in PHOTO_SUFFIXES + VIDEO_SUFFIXES or name.startswith("."):
            raise InputFileError(Path(name or "upload"), "is not a photograph or video this restorer reads "
                                 "(png, jpg, tif, bmp, webp; mp4, mov, mkv, avi, flv, m4v)")
        self.restorers.get(model)  # an unknown model is refused before the upload is read
        job = Job(uuid.uuid4().hex, self.folder / uuid.uuid4().hex, name, model)
        try:
            (job.folder / "out").mkdir(parents=True)
            part = job.folder / (name + ".part")
            left = length
            with part.open("wb") as f:
                while left > 0:
                    chunk = stream.read(min(left, 1 << 20))
                    if not chunk:
                        raise InputFileError(Path(name), f"upload ended after {length - left} of {length} bytes")
                    f.write(chunk)
                    left -= len(chunk)
            part.rename(job.folder / name)
        except BaseException:
            shutil.rmtree(job.folder, ignore_errors=True)
            raise
        with self.lock:
            self.jobs[job.id] = job
            self.waiting.append(job.id)
        self._queue.put(job.id)
        return job

    # ------------------------------------------------------------- the work
    def _work(self) -> None:
        while True:
            job_id = self._queue.get()
            if job_id is None or self._closed.is_set():
                return
            with self.lock:
                job = self.jobs.get(job_id)
                if job is None:
                    continue
                self.waiting.remove(job_id)
                job.state = "running"
            try:
                result = self._restore(job)
            except RUIGError as err:
                print(f"ruig-app: {err}")
                self._fail(job, _public(str(err), self.folder))
            except Exception as err:  # noqa: BLE001 - a fault of the app, not of the upload: one line on the page too
                print(f"ruig-app: internal error restoring {job.name!r}: {err.__class__.__name__}: {err}")
                self._fail(job, f"internal error ({err.__class__.__name__}: {_public(str(err), self.folder)})")
            else:
                print(f"ruig-app: restored {job.name} in {result['seconds']:.1f} s")
                with self.lock:
                    job.result, job.state, job.finished = result, "done", time.monotonic()

    def _fail(self, job: Job, message: str) -> None:
        shutil.rmtree(job.folder, ignore_errors=True)
        with self.lock:
            job.error, job.state, job.finished = message, "failed", time.monotonic()

    def _restore(self, job: Job) -> dict:
        from ruig.cli.restore import RestoreConfig, check_video_settings, restore_photo, restore_video
        from ruig.video import VIDEO_SUFFIXES

        src, dst = job.folder / job.name, job.folder / "out" / job.name
        cfg = RestoreConfig(input=str(src), output=str(dst.parent))
        check_video_settings(cfg)
        start = time.perf_counter()
        model_ = self.restorers.get(job.model)
        if src.suffix.lower() in VIDEO_SUFFIXES:
            from rich.progress import Progress

            with Progress(transient=True) as progress:
                restore_video(model_, src, dst, cfg, progress)
            kind = "video"
        else:
            restore_photo(model_, src, dst, cfg)
            kind = "photo"
        with self.lock:
            ids = uuid.uuid4().hex, uuid.uuid4().hex
            self.files[ids[0]], self.files[ids[1]] = src, dst
        return {"kind": kind, "name": job.name, "input_url": f"/files/{ids[0]}/{job.name}",
                "output_url": f"/files/{ids[1]}/{job.name}", "seconds": time.perf_counter() - start}

    def status(self, job_id: str) -> dict | None:
        """Where a job stands (None: no such job, or removed): queued with its position from
        1, running, done with its result, or failed with its one-line error."""
        with self.lock:
            job = self.jobs.get(job_id)
            if job is None:
                return None
            out = {"job": job.id, "state": job.state, "name": job.name}
            if job.state == "queued":
                out["position"] = self.waiting.index(job.id) + 1
            elif job.state == "done":
                out.update(job.result or {})
            elif job.state == "failed":
                out["error"] = job.error
            return out

    # ------------------------------------------------------------- clean-up
    def _used(self) -> int:
        return sum(j.size() for j in self.jobs.values()) if self.folder.is_dir() else 0

    def _remove(self, job: Job) -> None:
        shutil.rmtree(job.folder, ignore_errors=True)
        self.jobs.pop(job.id, None)
        for k in [k for k, v in self.files.items() if v.parent in (job.folder, job.folder / "out")]:
            del self.files[k]

    def sweep(self, extra: int = 0) -> None:
        """Remove the finished jobs older than ``keep_s``, then the oldest finished ones while
        the jobs hold more than the quota less ``extra`` bytes."""
        now = time.monotonic()
        with self.lock:
            done = sorted((j for j in self.jobs.values() if j.state in ("done", "failed")), key=lambda j: j.finished)
            for j in [j for j in done if now - j.finished > self.keep_s]:
                self._remove(j)
                done.remove(j)
            used = self._used()
            for j in done:
                if used + extra <= self.quota_bytes:
                    break
                used -= j.size()
                self._remove(j)

    def _sweep_forever(self) -> None:
        while not self._closed.wait(min(30.0, max(0.5, self.keep_s / 4))):
            self.sweep()

    def close(self) -> None:
        """Stop the workers (a restore under way is left to end) and remove everything."""
        self._closed.set()
        for _ in self._threads:
            self._queue.put(None)
        for t in self._threads:
            t.join(timeout=60)
        shutil.rmtree(self.folder, ignore_errors=True)


class Busy(RUIGError):
    """A request refused for now (queue full, quota full), with its HTTP status."""

    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".tif": "image/tiff",
          ".tiff": "image/tiff", ".bmp": "image/bmp", ".webp": "image/webp", ".mp4": "video/mp4",
          ".m4v": "video/mp4", ".mov": "video/quicktime", ".mkv": "video/x-matroska", ".avi": "video/x-msvideo",
          ".flv": "video/x-flv"}


def allowed_hosts(host: str, port: int) -> set[str]:
    """The ``Host`` header values the page answers: the loopback names and the address it
    serves, each with its port (and without, as a browser may leave out port 80). A page of
    another site that re-points its own name at this machine (DNS rebinding) sends its name
    and is refused."""
    names = {"127.0.0.1", "localhost", "[::1]"}
    names.add(f"[{host}]" if ":" in host and not host.startswith("[") else host)
    out = {f"{n}:{port}" for n in names}
    if port == 80:
        out |= names
    return {h.lower() for h in out}


def _wildcard(host: str) -> bool:
    return host in ("0.0.0.0", "::", "[::]", "")


def _ip_literal(host_header: str) -> bool:
    """True for an ``Host`` of a literal IP address (with a port): no name that a page could re-point."""
    import ipaddress

    h = host_header.rsplit(":", 1)[0] if not host_header.endswith("]") else host_header
    try:
        ipaddress.ip_address(h.strip("[]"))
        return True
    except ValueError:
        return False


def make_handler(session: Session, host: str, port: int):
    """The request handler of an app serving on ``host``:``port``."""
    options = "".join(f'<option value="{html.escape(n)}">{html.escape(n)}</option>' for n in session.restorers.names())
    keep = session.keep_s
    keep_text = f"{keep / 60:g} minutes" if keep >= 60 else f"{keep:g} s"
    page = PAGE.replace("__MODELS__", options).replace("__KEEP__", keep_text).encode()
    hosts = allowed_hosts(host, port)
    origins = {f"http://{h}" for h in hosts}

    class Handler(BaseHTTPRequestHandler):
        server_version = "ruig-app"
        default_request_version = "HTTP/1.0"  # a garbled request line gets a status line too, not HTTP/0.9's bare body
        timeout = 120  # a client that stops sending holds its thread no longer than this

        def log_message(self, fmt, *args):  # quiet: one line per restore is printed instead
            pass

        def _headers(self, status: int, ctype: str, length: int, extra: dict | None = None):
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(length))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            for k, v in (extra or {}).items():
                self.send_header(k, v)
            self.end_headers()

        def _send(self, status: int, body: bytes, ctype: str, extra: dict | None = None):
            self._headers(status, ctype, len(body), extra)
            self.wfile.write(body)

        def _json(self, status: int, obj: dict, close: bool = False):
            if close:  # the request's body was not read: the connection cannot carry another
                self.close_connection = True
            self._send(status, json.dumps(obj).encode(), "application/json", {"Connection": "close"} if close else None)

        def _drain(self, length: int) -> bool:
            """Read and drop a request body of ``length`` bytes (no memory kept); False when the
            client stops sending first."""
            left = length
            try:
                while left > 0:
                    chunk = self.rfile.read(min(left, 1 << 20))
                    if not chunk:
                        return False
                    left -= len(chunk)
            except OSError:
                return False
            return True

        def _host_ok(self) -> bool:
            h = (self.headers.get("Host") or "").strip().lower()
            if h in hosts or (_wildcard(host) and _ip_literal(h) and h.rsplit(":", 1)[-1] == str(port)):
                return True
            self._json(HTTPStatus.MISDIRECTED_REQUEST, {"error": f"this app answers only at {sorted(hosts)[0]}"}, close=True)
            return False

        def do_GET(self):
            if not self._host_ok():
                return
            if self.path in ("/", "/index.html"):
                return self._send(HTTPStatus.OK, page, "text/html; charset=utf-8",
                                  {"Content-Security-Policy": "default-src 'self'; script-src 'unsafe-inline' 'self'; "
                                   "style-src 'unsafe-inline'; img-src 'self'; media-src 'self'; frame-ancestors 'none'",
                                   "X-Frame-Options": "DENY"})
            parts = self.path.split("/")
            if len(parts) == 4 and parts[1] == "api" and parts[2] == "jobs":
                status = session.status(parts[3])
                if status is None:
                    return self._json(HTTPStatus.NOT_FOUND, {"error": "no such job (finished results are removed after a time)"})
                return self._json(HTTPStatus.OK, status)
            if len(parts) == 4 and parts[1] == "files":
                with session.lock:
                    path = session.files.get(parts[2])
                try:
                    f = path.open("rb") if path is not None and path.name == unquote(parts[3]) else None
                except OSError:  # removed meanwhile
                    f = None
                if f is not None:
                    with f:  # streamed: a video need not fit in memory
                        name = path.name.encode("ascii", "replace").decode().replace('"', "")
                        self._headers(HTTPStatus.OK, _TYPES.get(path.suffix.lower(), "application/octet-stream"),
                                      os.fstat(f.fileno()).st_size, {"Content-Disposition": f'inline; filename="{name}"'})
                        shutil.copyfileobj(f, self.wfile)
                    return
            self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

        def do_POST(self):
            if not self._host_ok():
                return
            origin = self.headers.get("Origin")
            if origin is not None and origin.strip().lower() not in origins:
                return self._json(HTTPStatus.FORBIDDEN, {"error": "requests from another site's page are refused"}, close=True)
            if self.path != "/api/restore":
                return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"}, close=True)
            try:
                length = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                length = -1
            if length <= 0:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": "the upload is empty"}, close=True)
            if length > session.max_upload_bytes:
                return self._json(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                                  {"error": f"the upload is {length / 2**20:.0f} MB, over this app's limit of "
                                            f"{session.max_upload_bytes / 2**20:.0f} MB (max_upload_mb=...)"}, close=True)
            name = unquote(self.headers.get("X-Filename", ""))
            model = unquote(self.headers.get("X-Model", ""))
            try:
                session.reserve(length)
            except Busy as err:  # the body is read and dropped, so that the client reads the answer
                return self._json(err.status, {"error": str(err)}, close=not self._drain(length))
            try:
                job = session.receive(name, model, self.rfile, length)
            except RUIGError as err:
                print(f"ruig-app: {err}")
                drained = self._drain(length) if not isinstance(err, InputFileError) or "upload ended" not in str(err) else False
                return self._json(HTTPStatus.BAD_REQUEST, {"error": _public(str(err), session.folder)}, close=not drained)
            except (OSError, ValueError) as err:  # the client went away, or the disk is full
                print(f"ruig-app: upload of {name!r} failed: {err.__class__.__name__}: {err}")
                return self._json(HTTPStatus.BAD_REQUEST, {"error": f"the upload failed ({err.__class__.__name__})"},
                                  close=True)
            finally:
                session.release()
            self._json(HTTPStatus.ACCEPTED, session.status(job.id) or {"job": job.id, "state": "queued"})

    return Handler


def _public(message: str, folder: Path) -> str:
    """An error for the page: the app's temporary folder left out of file names."""
    import re

    return re.sub(re.escape(str(folder)) + r"/[0-9a-f]{32}/(out/)?", "", message)


class _Server(ThreadingHTTPServer):
    """The standard threading server with room for many connections at once (the default
    backlog of 5 resets the sixth of a burst of uploads and polls)."""

    request_queue_size = 128
    daemon_threads = True


def serve(cfg: AppConfig) -> tuple[ThreadingHTTPServer, Session]:
    """The server (not yet serving) and its session; port 0 picks a free port."""
    if not 0 <= cfg.port <= 65535 or cfg.max_upload_mb < 1:
        raise InvalidParameterError(f"port must be in 0-65535 and max_upload_mb >= 1, got {cfg.port}, {cfg.max_upload_mb}")
    if cfg.queue_size < 1 or cfg.workers < 1 or not cfg.keep_minutes > 0 or cfg.disk_quota_mb < 1:
        raise InvalidParameterError(f"queue_size, workers and disk_quota_mb must be >= 1 and keep_minutes > 0, got "
                                    f"{cfg.queue_size}, {cfg.workers}, {cfg.disk_quota_mb}, {cfg.keep_minutes}")
    restorers = Restorers(cfg.ckpt_path)  # a bad ckpt_path fails here, in one line, before the page opens
    try:
        server = _Server((cfg.host, cfg.port), BaseHTTPRequestHandler)
    except OSError as err:
        raise InvalidParameterError(f"cannot listen on {cfg.host}:{cfg.port} ({err.strerror or err})") from None
    session = Session(restorers, cfg.max_upload_mb * 2**20, cfg.queue_size, cfg.workers,
                      cfg.keep_minutes * 60, cfg.disk_quota_mb * 2**20)
    server.RequestHandlerClass = make_handler(session, cfg.host, server.server_address[1])
    server.daemon_threads = True
    return server, session


@report_user_errors("ruig-app")
def run(cfg: AppConfig) -> None:
    import signal

    server, session = serve(cfg)
    shown = f"[{cfg.host}]" if ":" in cfg.host else cfg.host
    url = f"http://{'127.0.0.1' if _wildcard(cfg.host) else shown}:{server.server_address[1]}/"
    print(f"ruig-app: serving on {url} (Ctrl-C to stop)", flush=True)

    def stop(signum, frame):  # SIGTERM ends the app as Ctrl-C does: everything removed
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    if cfg.open_browser:
        threading.Timer(0.5, lambda: webbrowser.open(url)).start()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.server_close()
        session.close()
        print("ruig-app: stopped; uploads and results removed", flush=True)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="app")
def main(cfg: AppConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
