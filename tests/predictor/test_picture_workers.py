"""The pictures of ``predictor run`` drawn in worker processes (predictor/picture_workers.py):
the same outputs as drawn in the main process, failures reported as before, and no process and no
output left behind by a signal or a failure."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from predictor import picture_workers
from predictor.cli import main

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "examples/demo_elbow.toml"
LONG = REPO / "examples/long_line_1km.toml"


def _run_here(out: Path, workers: str, monkeypatch) -> None:
    monkeypatch.setenv(picture_workers.ENV, workers)
    assert main(["run", str(DEMO), "--out", str(out), "--particles", "300", "--seeds", "2", "--quiet"]) == 0


def _pixels(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im)


def test_pictures_drawn_in_workers_are_those_drawn_here(tmp_path, monkeypatch):
    """Same files, same summary and stations bytes (but the provenance's time and command), same pixels."""
    a, b = tmp_path / "workers", tmp_path / "here"
    _run_here(a, "1", monkeypatch)
    _run_here(b, "0", monkeypatch)
    listed = [json.loads((d / ".attrition-output.json").read_text())["files"] for d in (a, b)]
    assert listed[0] == listed[1] and {"report.png", "report_3d.png", "line.vtm", "report.html"} <= set(listed[0])

    def summary(d):
        s = json.loads((d / "summary.json").read_text())
        for k in ("created_utc", "command"):
            s["provenance"].pop(k)
        return {k: v for k, v in s.items() if k != "cost"}

    assert summary(a) == summary(b)
    assert (a / "stations.parquet").read_bytes() == (b / "stations.parquet").read_bytes()
    for name in ("report.png", "report_3d.png"):
        assert np.array_equal(_pixels(a / name), _pixels(b / name)), name
    for d in (a, b):
        page = (d / "report.html").read_text()
        assert 'id="line-3d-view"' in page and 'id="breakage-figure"' in page and "no 3D view" not in page


def _fails(message: str):
    raise ValueError(message)


def test_a_job_failure_comes_back_with_its_traceback():
    with picture_workers.PictureWorkers(("report",)) as w:
        w.submit(0, _fails, "no picture")
        with pytest.raises(ValueError, match="no picture") as info:
            w.result(0)
        assert any("in the picture worker process" in n for n in info.value.__notes__)
        w.submit(0, sorted, [3, 1, 2])       # the worker goes on after a failed job
        assert w.result(0) == [1, 2, 3]
        procs = list(w._procs)
    assert all(not p.is_alive() for p in procs)


# --------------------------------------------------------------------------- the command in a process of its own
def _env(tmp_path: Path, tag: str, patch: str | None = None) -> dict:
    """The environment of a `predictor run` subprocess: this tree first, a tag that its children
    inherit (to find them afterwards), and optionally a sitecustomize.py that breaks a picture
    in every process of the command (the workers included)."""
    path = [str(REPO)]
    if patch:
        site = tmp_path / "site"
        site.mkdir()
        (site / "sitecustomize.py").write_text(patch)
        path.insert(0, str(site))
    return {**os.environ, "PYTHONPATH": os.pathsep.join(path + [os.environ.get("PYTHONPATH", "")]),
            "PREDICTOR_TEST_TAG": tag, picture_workers.ENV: "1"}


def _tagged(tag: str) -> list[int]:
    """Processes whose environment carries the tag (the command and every process it started)."""
    found = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if f"PREDICTOR_TEST_TAG={tag}".encode() in (p / "environ").read_bytes().split(b"\0"):
                    found.append(int(p.name))
            except OSError:
                continue
    return found


def _none_left(tag: str, within_s: float = 10.0) -> bool:
    deadline = time.monotonic() + within_s
    while _tagged(tag) and time.monotonic() < deadline:
        time.sleep(0.1)
    return not _tagged(tag)


def _command(out: Path, particles: int = 300, seeds: int = 1, layout: Path = DEMO) -> list[str]:
    return [sys.executable, "-m", "predictor.cli", "run", str(layout), "--out", str(out), "--particles",
            str(particles), "--seeds", str(seeds), "--quiet"]


BREAK_3D = """import predictor.scene3d as s
def broken(*a, **k):
    raise RuntimeError("no OpenGL here")
s.draw_line_3d = broken
"""
BREAK_PNG = """import predictor.report as r
def broken(*a, **k):
    raise RuntimeError("no Agg here")
r.draw_report = broken
"""


def _run_patched(tmp_path, patch: str):
    """The command with ``patch`` run in every interpreter (the workers too): (result, out, tag); it must succeed."""
    tag, out = uuid.uuid4().hex, tmp_path / "out"
    res = subprocess.run(_command(out), env=_env(tmp_path, tag, patch), capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    return res, out, tag


def test_a_3d_failure_in_the_worker_is_a_warning_and_a_note(tmp_path):
    res, out, tag = _run_patched(tmp_path, BREAK_3D)
    assert "warning: report_3d.png not drawn (RuntimeError: no OpenGL here)" in res.stderr
    assert (out / "report.png").is_file() and not (out / "report_3d.png").exists() and not (out / "line").exists()
    assert "no 3D view: RuntimeError: no OpenGL here" in (out / "report.html").read_text()
    assert _none_left(tag)


CRASH_3D = """import os, predictor.scene3d as s
def crash(*a, **k):
    os._exit(3)               # as a crash in VTK's native code would end the worker
s.draw_line_3d = crash
"""


def test_a_crashed_3d_worker_is_a_3d_failure_not_a_lost_run(tmp_path):
    res, out, tag = _run_patched(tmp_path, CRASH_3D)
    assert "warning: report_3d.png not drawn (WorkerDied: the scene3d picture worker ended unexpectedly" in res.stderr
    assert (out / "report.png").is_file() and not (out / "report_3d.png").exists()
    page = (out / "report.html").read_text()
    assert "no 3D view: WorkerDied" in page and "line-3d-view" not in page
    assert _none_left(tag)


def test_a_report_png_failure_in_the_worker_loses_the_run_as_before(tmp_path):
    tag, out = uuid.uuid4().hex, tmp_path / "out"
    res = subprocess.run(_command(out), env=_env(tmp_path, tag, BREAK_PNG), capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert res.returncode == 1 and "RuntimeError: no Agg here" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["site"]     # no output, no partial folder
    assert _none_left(tag)


def test_a_finished_run_leaves_no_process(tmp_path):
    tag, out = uuid.uuid4().hex, tmp_path / "out"
    res = subprocess.run(_command(out), env=_env(tmp_path, tag), capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert _none_left(tag)


@pytest.mark.parametrize("when", ["monte_carlo", "pictures"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_workers_and_writes_nothing(tmp_path, sig, when):
    """SIGTERM to the command, or SIGINT to its process group (a Ctrl-C), during the Monte Carlo or
    while the workers draw: exit 128 + N, no traceback, no output folder, no process left."""
    tag, out = uuid.uuid4().hex, tmp_path / "out"
    proc = subprocess.Popen(_command(out, particles=10000, seeds=2, layout=LONG), env=_env(tmp_path, tag),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            start_new_session=True)
    try:
        if when == "pictures":
            line = proc.stdout.readline()                 # printed once the numbers are written
            assert line.startswith("breakage rate"), line
        else:
            deadline = time.monotonic() + 60
            while len(_tagged(tag)) < 3 and time.monotonic() < deadline:   # the command and its 2 workers
                time.sleep(0.05)
        assert proc.poll() is None, "the run ended before the signal"
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and f"interrupted by {sig.name}" in err, err
    assert list(tmp_path.iterdir()) == [], err
    assert _none_left(tag), [Path(f"/proc/{p}/cmdline").read_bytes() for p in _tagged(tag)]


def test_a_signal_taken_by_another_thread_while_the_workers_start_waits_for_them(monkeypatch):
    """A process-directed signal may land on another thread (OpenBLAS's, say) while the workers
    start; Python then runs its handler in the main thread at the next bytecode, inside
    Process.start, which would cut the data spawn sends the new worker (a traceback from it). The
    handler must run once every worker has started, and the workers must then be stopped."""
    import multiprocessing
    import threading

    from predictor import picture_workers as pw

    got = []

    def handler(n, _f):
        got.append(n)
        raise KeyboardInterrupt   # stands for the command's Interrupted

    fire = threading.Event()
    killer = threading.Thread(target=lambda: (fire.wait(), os.kill(os.getpid(), signal.SIGTERM)))
    killer.start()                # started before the mask is set: this thread takes the signal
    orig_start = multiprocessing.context.SpawnProcess.start
    starts = []

    def start(self):
        if not starts:
            fire.set()
            killer.join()
            time.sleep(0.05)      # bytecodes of the main thread: a pending handler would run here
        starts.append(self)
        orig_start(self)

    monkeypatch.setattr(multiprocessing.context.SpawnProcess, "start", start)
    old = signal.signal(signal.SIGTERM, handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with pw.PictureWorkers():
                pytest.fail("the block ran although a signal came while the workers started")
    finally:
        signal.signal(signal.SIGTERM, old)
    assert got == [signal.SIGTERM]
    assert len(starts) == len(pw.WARM)          # every worker started before the handler ran
    assert all(not p.is_alive() for p in starts) and multiprocessing.active_children() == []
