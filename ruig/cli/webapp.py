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

    ckpt_path: Optional[str] = None  # null: the restorer shipped in the package (ruig/weights/)
    host: str = "127.0.0.1"          # only this computer can open the page
    port: int = 7860                 # 0: any free port
    open_browser: bool = True        # open the page in the default browser
    max_upload_mb: int = 512         # larger uploads are refused with a message on the page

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
<p class="sub">Runs on this computer. Model: <b>__MODEL__</b></p>
<div id="drop">
 <div>Drop a photograph (png, jpg, tif, bmp, webp) or a video (mp4, mov, mkv, avi, flv, m4v) here, or choose one:</div>
 <div class="row">
  <input type="file" id="file" accept="image/*,video/*,.mkv,.flv,.avi">
  <label>Model <input type="text" id="model" size="40" placeholder="shipped restorer (or a checkpoint path)"></label>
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
$("restore").addEventListener("click", async () => {
  $("error").style.display = "none"; $("download").style.display = "none";
  $("compare").style.display = "none"; $("videos").style.display = "none";
  if (!chosen) { showError("Choose a photograph or a video first."); return; }
  $("status").textContent = "restoring " + chosen.name + " ...";
  try {
    const res = await fetch("/api/restore", { method: "POST", body: chosen,
      headers: { "X-Filename": encodeURIComponent(chosen.name), "X-Model": encodeURIComponent($("model").value) } });
    const out = await res.json();
    if (!res.ok) { showError(out.error || res.statusText); $("status").textContent = ""; return; }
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


class Restorers:
    """The restorers the page may use, loaded once each: the configured one (empty model
    field), or a checkpoint or .safetensors file named by path."""

    def __init__(self, default: str | None):
        self.default, self._models, self._lock = default, {}, threading.Lock()

    def get(self, name: str | None):
        from ruig.lit.checkpoint import load_restorer

        key = (name or "").strip() or self.default
        with self._lock:
            if key not in self._models:
                self._models[key] = load_restorer(key, map_location="cpu")
            return self._models[key]


class Session:
    """Uploads and results of one running app, in a temporary folder."""

    def __init__(self, restorers: Restorers, max_upload_bytes: int):
        self.restorers, self.max_upload_bytes = restorers, max_upload_bytes
        self.folder = Path(tempfile.mkdtemp(prefix="ruig-app-"))
        self.files: dict[str, Path] = {}
        self.lock = threading.Lock()

    def restore(self, name: str, data: bytes, model: str | None) -> dict:
        """Restore one upload as ruig-restore would; its folder is removed when it fails."""
        job = self.folder / uuid.uuid4().hex
        try:
            return self._restore(job, name, data, model)
        except BaseException:
            shutil.rmtree(job, ignore_errors=True)
            raise

    def _restore(self, job: Path, name: str, data: bytes, model: str | None) -> dict:
        from ruig.cli.restore import RestoreConfig, check_video_settings, restore_photo, restore_video
        from ruig.io import PHOTO_SUFFIXES
        from ruig.video import VIDEO_SUFFIXES

        name = Path(name).name  # no folders from the browser
        suffix = Path(name).suffix.lower()
        if not name or suffix not in PHOTO_SUFFIXES + VIDEO_SUFFIXES:
            raise InputFileError(Path(name or "upload"), "is not a photograph or video this restorer reads "
                                 "(png, jpg, tif, bmp, webp; mp4, mov, mkv, avi, flv, m4v)")
        (job / "out").mkdir(parents=True)
        src, dst = job / name, job / "out" / name
        src.write_bytes(data)
        cfg = RestoreConfig(input=str(src), output=str(dst.parent))
        check_video_settings(cfg)
        start = time.perf_counter()
        model_ = self.restorers.get(model)
        if suffix in VIDEO_SUFFIXES:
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
        return {"kind": kind, "name": name, "input_url": f"/files/{ids[0]}/{name}",
                "output_url": f"/files/{ids[1]}/{name}", "seconds": time.perf_counter() - start}


_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".tif": "image/tiff",
          ".tiff": "image/tiff", ".bmp": "image/bmp", ".webp": "image/webp", ".mp4": "video/mp4",
          ".m4v": "video/mp4", ".mov": "video/quicktime", ".mkv": "video/x-matroska", ".avi": "video/x-msvideo",
          ".flv": "video/x-flv"}


def make_handler(session: Session, model_name: str):
    page = PAGE.replace("__MODEL__", html.escape(model_name)).encode()

    class Handler(BaseHTTPRequestHandler):
        server_version = "ruig-app"

        def log_message(self, fmt, *args):  # quiet: one line per restore is printed instead
            pass

        def _headers(self, status: int, ctype: str, length: int, extra: dict | None = None):
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(length))
            self.send_header("Cache-Control", "no-store")
            for k, v in (extra or {}).items():
                self.send_header(k, v)
            self.end_headers()

        def _send(self, status: int, body: bytes, ctype: str):
            self._headers(status, ctype, len(body))
            self.wfile.write(body)

        def _json(self, status: int, obj: dict):
            self._send(status, json.dumps(obj).encode(), "application/json")

        def do_GET(self):
            if self.path in ("/", "/index.html"):
                return self._send(HTTPStatus.OK, page, "text/html; charset=utf-8")
            parts = self.path.split("/")
            if len(parts) == 4 and parts[1] == "files":
                path = session.files.get(parts[2])
                if path is not None and path.is_file():  # streamed: a video need not fit in memory twice
                    name = path.name.encode("ascii", "replace").decode().replace('"', "")
                    self._headers(HTTPStatus.OK, _TYPES.get(path.suffix.lower(), "application/octet-stream"),
                                  path.stat().st_size, {"Content-Disposition": f'inline; filename="{name}"'})
                    with path.open("rb") as f:
                        shutil.copyfileobj(f, self.wfile)
                    return
            self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

        def do_POST(self):
            if self.path != "/api/restore":
                return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})
            try:
                length = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                length = -1
            if length <= 0:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": "the upload is empty"})
            if length > session.max_upload_bytes:
                return self._json(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                                  {"error": f"the upload is {length / 2**20:.0f} MB, over this app's limit of "
                                            f"{session.max_upload_bytes / 2**20:.0f} MB (max_upload_mb=...)"})
            data = self.rfile.read(length)
            name = unquote(self.headers.get("X-Filename", ""))
            model = unquote(self.headers.get("X-Model", ""))
            try:
                result = session.restore(name, data, model)
            except RUIGError as err:
                print(f"ruig-app: {err}")
                return self._json(HTTPStatus.BAD_REQUEST, {"error": _public(str(err), session.folder)})
            except Exception as err:  # a fault of the app, not of the upload: one line on the page too
                print(f"ruig-app: internal error restoring {name!r}: {err.__class__.__name__}: {err}")
                return self._json(HTTPStatus.INTERNAL_SERVER_ERROR,
                                  {"error": f"internal error ({err.__class__.__name__}: {_public(str(err), session.folder)})"})
            print(f"ruig-app: restored {result['name']} in {result['seconds']:.1f} s")
            self._json(HTTPStatus.OK, result)

    return Handler


def _public(message: str, folder: Path) -> str:
    """An error for the page: the app's temporary folder left out of file names."""
    import re

    return re.sub(re.escape(str(folder)) + r"/[0-9a-f]{32}/(out/)?", "", message)


def serve(cfg: AppConfig) -> tuple[ThreadingHTTPServer, Session]:
    """The server (not yet serving) and its session; port 0 picks a free port."""
    if not 0 <= cfg.port <= 65535 or cfg.max_upload_mb < 1:
        raise InvalidParameterError(f"port must be in 0-65535 and max_upload_mb >= 1, got {cfg.port}, {cfg.max_upload_mb}")
    restorers = Restorers(cfg.ckpt_path)
    restorers.get(None)  # a bad ckpt_path fails here, in one line, before the page opens
    session = Session(restorers, cfg.max_upload_mb * 2**20)
    name = cfg.ckpt_path or "the shipped restorer"
    try:
        server = ThreadingHTTPServer((cfg.host, cfg.port), make_handler(session, name))
    except OSError as err:
        raise InvalidParameterError(f"cannot listen on {cfg.host}:{cfg.port} ({err.strerror or err})") from None
    server.daemon_threads = True
    return server, session


@report_user_errors("ruig-app")
def run(cfg: AppConfig) -> None:
    server, session = serve(cfg)
    url = f"http://{cfg.host}:{server.server_address[1]}/"
    print(f"ruig-app: serving on {url} (Ctrl-C to stop)", flush=True)
    if cfg.open_browser:
        threading.Timer(0.5, lambda: webbrowser.open(url)).start()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
        shutil.rmtree(session.folder, ignore_errors=True)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="app")
def main(cfg: AppConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
