"""ruig-app in a real browser: headless Chromium (Debian's package) driven by Playwright
uploads a photograph, waits for the result, downloads it and compares it with what
ruig-restore writes for the same file; a bad upload shows a readable error on the page.
Over HTTP: other Hosts and other sites' pages are refused, the model is picked by name
among those named at start, restores wait in a bounded queue, results are removed after a
time, over the quota and at SIGTERM, and an interrupted upload leaves nothing.

Outside CI the browser tests skip, with one line, when Playwright or Chromium is missing;
under CI (CI=true, where .ci/run installs both) that is an error."""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ruig.cli.webapp import AppConfig, serve

CHROMIUM = os.environ.get("RUIG_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _need_browser():
    missing = []
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("the playwright package (pip install playwright)")
    if not Path(CHROMIUM).is_file() and not shutil.which("chromium"):
        missing.append(f"Chromium at {CHROMIUM} (apt-get install chromium)")
    if missing:
        message = "browser test needs " + " and ".join(missing)
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture(scope="module")
def app():
    """The running app: its URL and its session (uploads and results)."""
    server, session = serve(AppConfig(port=0, open_browser=False))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/", session
    server.shutdown()
    server.server_close()
    session.close()


@pytest.fixture(scope="module")
def page(app):
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM if Path(CHROMIUM).is_file() else shutil.which("chromium"),
                                    args=FLAGS)
        ctx = browser.new_context(accept_downloads=True, viewport={"width": 1280, "height": 900})
        pg = ctx.new_page()
        pg.goto(app[0])
        yield pg
        browser.close()


def underwater_photo(path: Path) -> Path:
    """The embedded Middlebury Motorcycle RGB-D scene (shipped with scikit-image, no
    third-party photograph) rendered in Jerlov type II water at 5 m vertical depth
    (``scripts/embedded_restoration.py``): a real restoration for the README's screenshot."""
    from conftest import load_script

    _, img = load_script("embedded_restoration").rendered("II", 5.0)
    Image.fromarray((img[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)).save(path)
    return path


def upload_and_download(page, upload: Path, save_as: Path) -> tuple[Path, str]:
    """Upload a file on the page, wait for its result, download it; (saved path, the name the
    page suggested)."""
    page.set_input_files("#file", str(upload))
    page.click("#restore")
    page.wait_for_selector("#download", state="visible", timeout=120_000)
    with page.expect_download() as dl:
        page.click("#download")
    dl.value.save_as(save_as)
    return save_as, dl.value.suggested_filename


@pytest.mark.slow
def test_upload_restore_download_equals_ruig_restore(page, tmp_path):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from ruig.cli.restore import run

    photo = underwater_photo(tmp_path / "reef.png")
    got, suggested = upload_and_download(page, photo, tmp_path / "downloaded.png")
    assert page.locator("#compare").is_visible() and page.locator("#error").is_hidden()
    assert suggested == "reef.png"

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        cfg = compose("restore", overrides=[f"input={photo}", f"output={tmp_path / 'cli'}"])
    run(cfg)
    assert got.read_bytes() == (tmp_path / "cli" / "reef.png").read_bytes()
    assert got.read_bytes() != photo.read_bytes()
    # the slider moves the boundary between input and restored
    page.fill("#slider", "20")
    assert "20%" in page.get_attribute("#after", "style")
    page.fill("#slider", "50")
    page.screenshot(path=str(tmp_path / "page.png"))
    if os.environ.get("RUIG_APP_SCREENSHOT"):  # the README's screenshot: RUIG_APP_SCREENSHOT=docs/app.png
        page.screenshot(path=os.environ["RUIG_APP_SCREENSHOT"])


def test_bad_upload_shows_a_readable_error(page, app, tmp_path):
    jobs_before = set(app[1].folder.iterdir())
    bad = tmp_path / "holiday.jpg"
    bad.write_text("this is a text file, not a photograph")
    page.set_input_files("#file", str(bad))
    page.click("#restore")
    page.wait_for_selector("#error", state="visible", timeout=60_000)
    text = page.inner_text("#error")
    assert text.startswith("holiday.jpg: not a readable image") and "Traceback" not in text
    assert page.locator("#download").is_hidden()
    assert set(app[1].folder.iterdir()) == jobs_before  # the failed upload's folder is gone


def request(url: str, method: str = "GET", path: str = "/", body: bytes | None = None, headers: dict | None = None):
    """(status, parsed JSON or the raw body) of one request; ``headers`` may set Host itself."""
    import http.client
    import json
    from urllib.parse import urlsplit

    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        res = conn.getresponse()
        data = res.read()
    finally:
        conn.close()
    try:
        return res.status, json.loads(data)
    except ValueError:
        return res.status, data


def upload(url: str, data: bytes, name: str, model: str = "", headers: dict | None = None):
    from urllib.parse import quote

    return request(url, "POST", "/api/restore", data, {"X-Filename": quote(name), "X-Model": quote(model), **(headers or {})})


def finished(url: str, job: str, timeout: float = 120.0) -> dict:
    """The job's final status (done or failed), polled as the page does."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        status, out = request(url, path=f"/api/jobs/{job}")
        assert status == 200, out
        if out["state"] in ("done", "failed"):
            return out
        time.sleep(0.05)
    raise AssertionError(f"job {job} did not finish in {timeout} s")


def png_bytes(size=(24, 16), colour=(30, 120, 140)) -> bytes:
    import io

    buf = io.BytesIO()
    Image.new("RGB", size, colour).save(buf, "PNG")
    return buf.getvalue()


def test_an_internal_fault_answers_in_one_line_and_keeps_serving(app, monkeypatch):
    """A fault of the app itself (not of the upload) fails its job with one line, not a
    dropped connection or a dead worker; the next request is served."""
    from ruig.cli import restore as restore_cli

    url, session = app

    def broken(*args, **kwargs):
        raise RuntimeError("disk controller on fire")

    monkeypatch.setattr(restore_cli, "restore_photo", broken)
    status, out = upload(url, b"x" * 10, "a.png")
    assert status == 202 and out["state"] in ("queued", "running")
    final = finished(url, out["job"])
    assert final["state"] == "failed" and final["error"] == "internal error (RuntimeError: disk controller on fire)"
    assert not (session.folder / out["job"]).exists()
    monkeypatch.undo()
    status, out = upload(url, png_bytes(), "b.png")
    assert status == 202 and finished(url, out["job"])["state"] == "done"  # the worker lives on
    status, body = request(url)
    assert status == 200 and b"RUIG underwater restorer" in body


def test_other_hosts_and_other_sites_pages_are_refused(app):
    """DNS rebinding (a page of another site whose name now points here) sends its own Host:
    refused, before anything is read; a POST from another site's page (its Origin) too. The
    loopback names with the app's port are served."""
    url, session = app
    port = url.rstrip("/").rsplit(":", 1)[1]
    jobs = set(session.folder.iterdir())
    for host in ("evil.example:" + port, "evil.example", "127.0.0.1:1", "localhost.evil.example:" + port, ""):
        status, out = request(url, headers={"Host": host})
        assert status == 421 and "answers only at" in out["error"], host
        status, out = upload(url, png_bytes(), "a.png", headers={"Host": host})
        assert status == 421, host
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}"):
        assert request(url, headers={"Host": host})[0] == 200
    for origin in ("http://evil.example", f"http://evil.example:{port}", "null", f"https://127.0.0.1:{port}"):
        status, out = upload(url, png_bytes(), "a.png", headers={"Origin": origin})
        assert status == 403 and "another site" in out["error"], origin
    assert set(session.folder.iterdir()) == jobs  # nothing was written for any of them
    status, out = upload(url, png_bytes(), "a.png", headers={"Origin": f"http://localhost:{port}"})
    assert status == 202 and finished(url, out["job"])["state"] == "done"


def test_the_page_picks_a_model_by_name_never_by_path(app, tmp_path):
    url, session = app
    status, body = request(url)
    assert b'<option value="shipped restorer">' in body and b'type="text" id="model"' not in body
    (tmp_path / "notes.txt").write_text("name:x:0:0")
    for model in (str(tmp_path / "notes.txt"), "/etc/passwd", str(tmp_path / "missing.ckpt"), "../shipped restorer"):
        status, out = upload(url, png_bytes(), "a.png", model=model)
        assert status == 400 and out["error"].startswith("no model named") and "it offers: shipped restorer" in out["error"]
    # whether a file exists is not told: the same answer for a file that exists and one that does not
    assert upload(url, png_bytes(), "a.png", model="/etc/passwd")[1]["error"].replace("/etc/passwd", "X") == \
        upload(url, png_bytes(), "a.png", model="/no/such/file")[1]["error"].replace("/no/such/file", "X")


def test_a_folder_of_checkpoints_offers_each_and_skips_a_bad_one(tmp_path):
    from ruig.cli.webapp import SHIPPED, Restorers
    from ruig.lit.checkpoint import load_restorer, save_weights
    from ruig.errors import RUIGError

    save_weights(load_restorer(None), tmp_path / "copy.safetensors")
    (tmp_path / "broken.ckpt").write_text("not a checkpoint")
    (tmp_path / "readme.txt").write_text("ignored")
    lines = []
    r = Restorers(str(tmp_path), warn=lines.append)
    assert r.names() == ["copy.safetensors", SHIPPED] and r.default == "copy.safetensors"
    assert len(lines) == 1 and "broken.ckpt" in lines[0] and "not a PyTorch checkpoint" in lines[0]
    (tmp_path / "empty").mkdir()
    with pytest.raises(RUIGError, match="empty: holds no checkpoint"):
        Restorers(str(tmp_path / "empty"))


def _gate_restores(monkeypatch) -> threading.Event:
    """Photo restores wait until the returned event is set (then restore as usual)."""
    from ruig.cli import restore as restore_cli

    gate = threading.Event()
    real = restore_cli.restore_photo

    def slow(*args, **kwargs):
        assert gate.wait(60)
        return real(*args, **kwargs)

    monkeypatch.setattr(restore_cli, "restore_photo", slow)
    return gate


def _blocking_session(monkeypatch, **kw):
    """A session whose restores wait for ``gate`` (a threading.Event) to be set."""
    from ruig.cli.webapp import Restorers, Session

    gate = _gate_restores(monkeypatch)
    return Session(Restorers(None), 2**20, **kw), gate


def test_restores_wait_in_a_bounded_queue_with_their_position(monkeypatch):
    import io
    import time

    from ruig.cli.webapp import Busy

    session, gate = _blocking_session(monkeypatch, queue_size=2)
    try:
        jobs = []
        for i in range(3):  # one running, two waiting
            session.reserve(100)
            try:
                data = png_bytes()
                jobs.append(session.receive(f"p{i}.png", "", io.BytesIO(data), len(data)))
            finally:
                session.release()
            time.sleep(0.2)
        assert session.status(jobs[0].id)["state"] == "running"
        assert [session.status(j.id)["position"] for j in jobs[1:]] == [1, 2]
        with pytest.raises(Busy, match="busy: 2 restores are waiting") as err:
            session.reserve(100)
        assert err.value.status == 503
        gate.set()
        end = time.monotonic() + 60
        while any(session.status(j.id)["state"] != "done" for j in jobs) and time.monotonic() < end:
            time.sleep(0.05)
        assert all(session.status(j.id)["state"] == "done" for j in jobs)
        session.reserve(100)  # room again
        session.release()
    finally:
        gate.set()
        session.close()
    assert not session.folder.exists()


def test_a_busy_app_answers_503_that_the_client_can_read(monkeypatch):
    """Over the queue, the upload is read and dropped and the client reads a 503 with its
    line (not a reset connection); a burst of connections at once is accepted."""
    from concurrent.futures import ThreadPoolExecutor

    gate = _gate_restores(monkeypatch)
    server, session = serve(AppConfig(port=0, open_browser=False, queue_size=1))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}/"
    try:
        big = png_bytes((400, 300))
        assert upload(url, big, "first.png")[0] == 202  # running (waits for the gate)
        import time

        time.sleep(0.3)
        assert upload(url, big, "second.png")[0] == 202  # waiting: the queue is full
        status, out = upload(url, os.urandom(4 << 20), "third.png")  # more than a socket buffer holds
        assert status == 503 and out["error"].startswith("busy: 1 restores are waiting (queue_size=1)")
        with ThreadPoolExecutor(40) as pool:  # 40 connections at once: none reset
            assert set(pool.map(lambda _: request(url)[0], range(40))) == {200}
    finally:
        gate.set()
        server.shutdown()
        server.server_close()
        session.close()


def test_results_are_removed_after_a_time_and_over_the_quota(monkeypatch):
    import io
    import time

    from ruig.cli.webapp import Busy, Restorers, Session

    session = Session(Restorers(None), 2**20, keep_s=3600, quota_bytes=3 * len(png_bytes((200, 150))) + 3000)
    try:
        def done_job(i):
            data = png_bytes((200, 150), (i * 40, 100, 120))
            session.reserve(len(data))
            try:
                job = session.receive(f"p{i}.png", "", io.BytesIO(data), len(data))
            finally:
                session.release()
            end = time.monotonic() + 60
            while session.status(job.id)["state"] != "done" and time.monotonic() < end:
                time.sleep(0.02)
            return job

        first, second = done_job(0), done_job(1)
        assert first.folder.is_dir() and second.folder.is_dir()
        third = done_job(2)  # over the quota: the oldest result goes first
        assert not first.folder.exists() and session.status(first.id) is None
        assert second.folder.is_dir() and third.folder.is_dir()
        with pytest.raises(Busy, match="disk quota is full") as err:
            session.reserve(10 * 2**20)
        assert err.value.status == 507
        session.keep_s = 0.01
        time.sleep(0.05)
        session.sweep()
        assert session.jobs == {} and list(session.folder.iterdir()) == []
    finally:
        session.close()
    assert not session.folder.exists()


def test_an_interrupted_upload_leaves_nothing(app):
    import socket

    url, session = app
    port = int(url.rstrip("/").rsplit(":", 1)[1])
    before = set(session.folder.iterdir())
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"POST /api/restore HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nX-Filename: cut.png\r\n"
                  f"Content-Length: 100000\r\n\r\n".encode() + b"\x89PNG" + b"0" * 1000)
    import time

    end = time.monotonic() + 10
    while set(session.folder.iterdir()) != before and time.monotonic() < end:
        time.sleep(0.05)
    assert set(session.folder.iterdir()) == before and session.uploading == 0


@pytest.mark.slow
def test_sigterm_removes_every_upload_and_result(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "ruig.cli.webapp", "port=0", "open_browser=false"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert "serving on http://127.0.0.1:" in line, line
        url = line.split("serving on ")[1].split()[0]
        status, out = upload(url, png_bytes(), "a.png")
        assert status == 202 and finished(url, out["job"])["state"] == "done"
        assert len(list(tmp_path.glob("ruig-app-*/*/out/a.png"))) == 1
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=60)[0]
    finally:
        proc.kill()
    assert proc.returncode == 0 and "uploads and results removed" in rest
    assert list(tmp_path.iterdir()) == []


def test_the_page_shows_its_place_in_the_queue(page, app, tmp_path, monkeypatch):
    """Two restores ahead of it (one running, one waiting): the page says it is number 2 in
    the queue, then shows its result when they are done."""
    url, session = app
    gate = _gate_restores(monkeypatch)
    try:
        ahead = [upload(url, png_bytes(), f"ahead{i}.png")[1]["job"] for i in range(2)]
        photo = tmp_path / "mine.png"
        photo.write_bytes(png_bytes((32, 24), (20, 90, 100)))
        page.set_input_files("#file", str(photo))
        page.click("#restore")
        import time

        end = time.monotonic() + 30  # polled here: the page's CSP forbids the eval that wait_for_function uses
        while "in the queue" not in page.inner_text("#status") and time.monotonic() < end:
            time.sleep(0.05)
        assert page.inner_text("#status") == "mine.png: waiting, number 2 in the queue"
    finally:
        gate.set()
    page.wait_for_selector("#download", state="visible", timeout=120_000)
    assert page.inner_text("#status").startswith("done: mine.png")
    assert all(finished(url, j)["state"] == "done" for j in ahead)


def test_bad_checkpoint_refused_in_one_line(tmp_path):
    from ruig.errors import RUIGError

    (tmp_path / "w.safetensors").write_bytes(b"not weights")
    with pytest.raises(RUIGError, match="w.safetensors"):
        serve(AppConfig(ckpt_path=str(tmp_path / "w.safetensors"), port=0, open_browser=False))


def test_video_upload_plays_side_by_side_and_downloads(page, tmp_path):
    import av

    from ruig.video import probe

    clip = tmp_path / "dive.mp4"
    with av.open(str(clip), "w") as out:
        s = out.add_stream("libx264", rate=10)
        s.width, s.height, s.pix_fmt, s.options = 64, 48, "yuv420p", {"preset": "ultrafast"}
        for i in range(10):
            rgb = np.zeros((48, 64, 3), np.uint8) + np.array([40, 110 + 5 * i, 120], np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                out.mux(p)
        for p in s.encode(None):
            out.mux(p)
    got, _ = upload_and_download(page, clip, tmp_path / "restored.mp4")
    assert page.locator("#videos").is_visible() and page.locator("#compare").is_hidden()
    info = probe(got)
    assert (info.width, info.height, info.frames, info.codec) == (64, 48, 10, "h264")
