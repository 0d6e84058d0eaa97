"""ruig-app in a real browser: headless Chromium (Debian's package) driven by Playwright
uploads a photograph, waits for the result, downloads it and compares it with what
ruig-restore writes for the same file; a bad upload shows a readable error on the page.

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
    shutil.rmtree(session.folder, ignore_errors=True)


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


def test_an_internal_fault_answers_in_one_line_and_keeps_serving(app, monkeypatch):
    """A fault of the app itself (not of the upload) is a 500 with one line, not a dropped
    connection; the next request is served."""
    import json
    import urllib.error
    import urllib.request

    from ruig.cli import restore as restore_cli

    url, session = app

    def broken(*args, **kwargs):
        raise RuntimeError("disk controller on fire")

    monkeypatch.setattr(restore_cli, "restore_photo", broken)
    req = urllib.request.Request(url + "api/restore", data=b"x" * 10, method="POST", headers={"X-Filename": "a.png"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=60)
    assert err.value.code == 500
    assert json.loads(err.value.read())["error"] == "internal error (RuntimeError: disk controller on fire)"
    with urllib.request.urlopen(url, timeout=60) as res:
        assert res.status == 200 and b"RUIG underwater restorer" in res.read()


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
