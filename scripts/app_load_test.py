"""Load test of ``ruig-app`` on 127.0.0.1: many uploads at once, each answered with the file
``ruig-restore`` writes for it, peak memory bounded, nothing left on disk afterwards.

    python scripts/app_load_test.py                     # 20 photographs and 2 clips of ../shared/data
    python scripts/app_load_test.py --photos a.jpg b.png --clips c.mp4

The app runs as its own process (``python -m ruig.cli.webapp port=0``, default settings but a
temporary folder of its own). Every upload starts at once, one thread each; one that finds the
queue full (503 busy) tries again after half a second, as the page's user would. Each result is
downloaded and compared byte for byte with ``ruig-restore``'s output for the same file, written
in the same run. Memory: the app's peak resident set (VmHWM) against its resident set once
started (the restorer loaded), and against ``ruig-restore``'s own peak for the same files. Then
the app gets SIGTERM, and its temporary folder must be empty. Prints JSON; exit status 1 when
any check fails."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from urllib.parse import quote

from ruig.native import cpu_name

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RUIG_SHARED", REPO.parent / "shared"))


def _default_inputs() -> tuple[list[Path], list[Path]]:
    photos_dir, clips_dir = SHARED / "data" / "real_underwater", SHARED / "data" / "real_video"
    for d in (photos_dir, clips_dir):
        if not d.is_dir():
            sys.exit(f"app_load_test: error: {d}: no such folder (set RUIG_SHARED or pass --photos/--clips)")
    photos = sorted(p for p in photos_dir.iterdir() if p.suffix.lower() in (".jpg", ".png") and "reference" not in p.name)
    clips = [clips_dir / "noaa_rov_deepsea_coral_640x360.mp4", clips_dir / "fishclef_reef_green_320x240.flv"]
    return photos[:20], [c for c in clips if c.is_file()]


def _request(port: int, method: str, path: str, body=None, headers=None):
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=600)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        res = conn.getresponse()
        return res.status, res.read()
    finally:
        conn.close()


def _vm(pid: int, key: str) -> float:
    """A /proc/PID/status figure in MB (VmRSS, VmHWM)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _client(port: int, path: Path, out: Path, record: dict) -> None:
    """Upload ``path`` (retrying while the app is busy), poll its job, download the result."""
    try:
        _upload(port, path, out, record)
    except Exception as err:  # noqa: BLE001 - reported as this upload's failure
        record["error"] = f"{err.__class__.__name__}: {err}"


def _upload(port: int, path: Path, out: Path, record: dict) -> None:
    retries, start = 0, time.perf_counter()
    while True:
        with path.open("rb") as f:  # http.client streams a file object
            status, body = _request(port, "POST", "/api/restore", f,
                                    {"X-Filename": quote(path.name), "Content-Length": str(path.stat().st_size)})
        if status != 503:
            break
        retries += 1
        time.sleep(0.5)
    record.update(status=status, busy_retries=retries)
    if status != 202:
        record["error"] = body.decode(errors="replace")[:200]
        return
    job = json.loads(body)["job"]
    while True:
        status, body = _request(port, "GET", f"/api/jobs/{job}")
        state = json.loads(body)
        if state["state"] in ("done", "failed"):
            break
        time.sleep(0.2)
    record["state"] = state["state"]
    if state["state"] != "done":
        record["error"] = state.get("error", "")
        return
    status, data = _request(port, "GET", state["output_url"])
    out.write_bytes(data)
    record["seconds"] = time.perf_counter() - start


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photos", nargs="*", type=Path, help="photographs to upload (default: 20 of real_underwater/)")
    ap.add_argument("--clips", nargs="*", type=Path, help="clips to upload (default: 2 of real_video/)")
    args = ap.parse_args(argv)
    if args.photos is None and args.clips is None:
        photos, clips = _default_inputs()
    else:
        photos, clips = list(args.photos or []), list(args.clips or [])
    for p in photos + clips:
        if not p.is_file():
            sys.exit(f"app_load_test: error: {p}: no such file")
    names = [p.name for p in photos + clips]
    if len(set(names)) != len(names):
        sys.exit("app_load_test: error: two inputs share a file name")
    work = Path(tempfile.mkdtemp(prefix="ruig-load-"))
    try:
        # ruig-restore's files for the same inputs (one folder of links), and its peak memory
        src = work / "inputs"
        src.mkdir()
        for p in photos + clips:
            (src / p.name).symlink_to(p.resolve())
        t0 = time.perf_counter()
        cli = subprocess.run([sys.executable, "-c", "import resource, sys\nfrom ruig.cli.restore import main\n"
                              "sys.argv = ['ruig-restore'] + sys.argv[1:]\ntry:\n    main()\nfinally:\n"
                              "    print('PEAK', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)",
                              f"input={src}", f"output={work / 'cli'}"], capture_output=True, text=True)
        cli_s = time.perf_counter() - t0
        if cli.returncode != 0:
            sys.exit(f"app_load_test: error: ruig-restore failed: {cli.stderr.strip().splitlines()[-1:]}")
        cli_peak = int([ln for ln in cli.stderr.splitlines() if ln.startswith("PEAK")][-1].split()[1]) / 1024

        tmp = work / "app_tmp"
        tmp.mkdir()
        proc = subprocess.Popen([sys.executable, "-m", "ruig.cli.webapp", "port=0", "open_browser=false"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "TMPDIR": str(tmp)})
        try:
            line = proc.stdout.readline()
            if "serving on" not in line:
                sys.exit(f"app_load_test: error: ruig-app did not start: {line.strip()}")
            port = int(line.split("serving on ")[1].split()[0].rstrip("/").rsplit(":", 1)[1])
            rss_started = _vm(proc.pid, "VmRSS")
            (work / "app").mkdir()
            records = {p.name: {} for p in photos + clips}
            threads = [threading.Thread(target=_client, args=(port, p, work / "app" / p.name, records[p.name]))
                       for p in photos + clips]
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            app_s = time.perf_counter() - t0
            peak = _vm(proc.pid, "VmHWM")
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        left = [str(p.relative_to(tmp)) for p in tmp.rglob("*")]
        equal = {n: (work / "app" / n).is_file() and (work / "app" / n).read_bytes() == (work / "cli" / n).read_bytes()
                 for n in names}
        report = {
            "uploads": {"photos": len(photos), "clips": len(clips), "at_once": len(names)},
            "answered_done": sum(r.get("state") == "done" for r in records.values()),
            "equal_to_ruig_restore": sum(equal.values()),
            "busy_retries": sum(r.get("busy_retries", 0) for r in records.values()),
            "failures": {n: r.get("error") for n, r in records.items() if r.get("state") != "done"},
            "seconds": {"app_all": round(app_s, 1), "ruig_restore_all": round(cli_s, 1), "ratio": round(app_s / cli_s, 2)},
            "memory_mb": {"app_started": round(rss_started, 1), "app_peak": round(peak, 1),
                          "ruig_restore_peak": round(cli_peak, 1), "app_peak_vs_ruig_restore": round(peak / cli_peak, 2)},
            "exit_code": proc.returncode,
            "left_on_disk": left,
            "cpu": f"{cpu_name()} ({os.cpu_count()} cores)",
        }
        report["pass"] = bool(report["answered_done"] == len(names) and report["equal_to_ruig_restore"] == len(names)
                              and not left and proc.returncode == 0)
        print(json.dumps(report, indent=2))
        return 0 if report["pass"] else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
