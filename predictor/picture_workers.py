"""The pictures of ``predictor run`` drawn in worker processes, beside the forecast (issue #22).

report.png (matplotlib) and report_3d.png, line.vtm and the interactive view of report.html
(pyvista, trame-vtk) need nothing of the main process but the finished forecast, yet their
imports (about 0.8 s) and drawing (about 2.5 s) used to run one after the other once the numbers
were written. :class:`PictureWorkers` starts two fresh interpreters (multiprocessing "spawn": the
main process runs numba threads, which a fork must not copy) when the command starts; they import
their libraries while the forecast runs on the other core, and draw side by side once it is done
(:func:`draw_pictures`, called by ``forecast.write_forecast``).

Exits: the workers ignore SIGINT (a Ctrl-C reaches the whole process group; the main process
decides) and are stopped (SIGTERM, then SIGKILL) when the ``with`` block is left by an exception,
:class:`~predictor.interrupts.Interrupted` included, before the output folder is removed; a worker
whose main process died sees its pipe close and exits. No process outlives the command.
"""
from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import threading
import traceback
from pathlib import Path

# what each worker imports before its first job (while the forecast runs)
WARM = ("report", "scene3d")
JOIN_S = 5.0          # the wait for a worker to leave on its own, then for SIGTERM, before SIGKILL

_HELD = {signal.SIGINT, signal.SIGTERM}   # blocked while the workers start

# PREDICTOR_PICTURE_WORKERS=0: draw in the main process (library callers always do)
ENV = "PREDICTOR_PICTURE_WORKERS"


def enabled() -> bool:
    """Whether ``predictor run`` draws in worker processes (default yes; ``PREDICTOR_PICTURE_WORKERS=0`` no)."""
    return os.environ.get(ENV, "1").strip().lower() not in ("0", "no", "false", "off", "")


def _warm(kind: str) -> None:
    """Import what the worker's pictures need and draw a throw-away picture of each kind (the fonts
    and the text layout of matplotlib; VTK's EGL context and shaders): work that does not depend on
    the forecast, done while it runs. Nothing is written; the real pictures are unchanged to the pixel."""
    if kind == "report":
        import io

        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from . import report  # noqa: F401

        fig = Figure(figsize=(1, 1), dpi=30, layout="constrained")
        ax = fig.add_subplot()
        ax.plot([0.0, 1.0])
        ax.set_title("warm-up", fontsize=7)
        ax.text(0.0, 0.0, "warm-up", fontweight="bold")
        FigureCanvasAgg(fig).print_png(io.BytesIO())
    elif kind == "scene3d":
        import matplotlib.image  # noqa: F401

        from . import report_html, scene3d

        pv = scene3d.offscreen_pyvista()
        p = pv.Plotter(off_screen=True, window_size=(8, 8))    # imports pyvista.plotting (about 0.6 s)
        try:
            p.add_mesh(pv.Sphere())
            p.screenshot(return_img=True)
        finally:
            p.close()
        if report_html.INTERACTIVE_3D:
            import trame_vtk.modules.vtk.serializers  # noqa: F401


def _portable(exc: BaseException) -> BaseException:
    """The exception itself if it survives pickling, else a RuntimeError with its type and message."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any unpicklable exception
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _worker_main(conn, kind: str) -> None:
    """A worker's loop: warm up, then run each job ``(fn, args)`` received and send back
    ``("ok", result)`` or ``("error", exception, traceback text)``; ``None`` or a closed pipe ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)   # blocked by the parent while starting us
    try:
        _warm(kind)
    except Exception:  # noqa: BLE001 - the job itself reports what is missing
        pass
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        fn, args = job
        try:
            reply = ("ok", fn(*args))
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the main process
            reply = ("error", _portable(exc), traceback.format_exc())
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return


class WorkerDied(RuntimeError):
    """A picture worker ended without replying (killed, or crashed in a native library)."""


class PictureWorkers:
    """Worker processes, one per entry of ``kinds`` (see :data:`WARM`), started on ``__enter__``.
    ``submit(i, fn, *args)`` sends a job (a module-level function and picklable arguments) to worker
    ``i``; ``result(i)`` waits for its reply and returns it or raises the job's exception (with the
    worker's traceback as a note). Leaving the block (or :meth:`stop`) terminates them: normally
    they are idle by then, every reply received; after an exception they may be drawing."""

    def __init__(self, kinds: tuple[str, ...] = WARM):
        self.kinds = tuple(kinds)
        self._procs: list = []
        self._conns: list = []

    def __enter__(self) -> "PictureWorkers":
        import multiprocessing
        from multiprocessing import resource_tracker

        ctx = multiprocessing.get_context("spawn")
        resource_tracker.ensure_running()   # first: starting it unblocks SIGINT and SIGTERM again
        # a signal while a worker starts would cut the data spawn sends it (a traceback from the worker)
        # or leave a started worker unrecorded: held until all have started. Blocking it in this
        # thread is not enough: another thread of the process (OpenBLAS's, say) may take it, and
        # Python then runs the handler here at the next bytecode, inside Process.start. So the
        # handlers only note it meanwhile, and it is raised again once every worker has started.
        # The workers inherit the mask and unblock once they run their loop.
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
        held: list[int] = []
        main = threading.current_thread() is threading.main_thread()   # handlers are the main thread's
        handlers = {s: signal.signal(s, lambda n, _f: held.append(n)) for s in _HELD} if main else {}
        try:
            for kind in self.kinds:
                mine, theirs = ctx.Pipe(duplex=True)
                p = ctx.Process(target=_worker_main, args=(theirs, kind), name=f"predictor-{kind}", daemon=True)
                p.start()
                theirs.close()       # our copy: the worker sees EOF once we are gone
                self._procs.append(p)
                self._conns.append(mine)
        except BaseException:
            self.stop()
            raise
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)   # one blocked meanwhile comes now: noted too
            for s, h in handlers.items():
                signal.signal(s, h)
        try:
            for n in held[:1]:
                signal.raise_signal(n)   # one taken by another thread meanwhile: to the command's own handler
        except BaseException:
            self.stop()
            raise
        return self

    def submit(self, i: int, fn, *args) -> None:
        self._conns[i].send((fn, args))

    def result(self, i: int):
        """The reply of worker ``i`` to its last job (raises the job's exception)."""
        try:
            reply = self._conns[i].recv()
        except (EOFError, OSError):
            from .interrupts import STOP, check_stop

            if STOP.is_set():
                check_stop()
            code = self._procs[i].exitcode if self._procs[i].exitcode is not None else "unknown"
            raise WorkerDied(f"the {self.kinds[i]} picture worker ended unexpectedly (exit code {code})") from None
        if reply[0] == "ok":
            return reply[1]
        exc = reply[1]
        if hasattr(exc, "add_note"):
            exc.add_note("in the picture worker process:\n" + reply[2].rstrip())
        raise exc

    def stop(self) -> None:
        """Terminate the workers (SIGTERM, then SIGKILL after JOIN_S) and wait for them: no orphans."""
        for p in self._procs:
            if p.is_alive():
                p.terminate()
        self._reap()

    def _reap(self) -> None:
        for p in self._procs:
            p.join(JOIN_S)
            if p.is_alive():
                p.kill()
                p.join()
        for c in self._conns:
            c.close()
        self._procs, self._conns = [], []

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.stop()
            return
        # every reply is in, so every picture is written: the idle workers are terminated rather than
        # waited for (their interpreter and OpenGL teardown took about 0.2 s)
        self.stop()


@contextlib.contextmanager
def maybe_workers():
    """Started :class:`PictureWorkers` for ``predictor run``, or None (draw in the main process) when
    ``PREDICTOR_PICTURE_WORKERS=0`` or when they cannot be started (the pictures then cost time, not the run)."""
    workers = None
    if enabled():
        try:
            workers = PictureWorkers().__enter__()
        except OSError as exc:
            print(f"note: pictures drawn in this process (no worker processes: {exc})", file=sys.stderr)
    if workers is None:
        yield None
        return
    try:
        yield workers
    finally:
        workers.stop()       # idle after a finished run; stopped mid-drawing after an exception


def draw_pictures(out: Path, fc, workers: PictureWorkers | None = None) -> None:
    """report.png, report_3d.png + line.vtm (+ line/) and report.html of the forecast ``fc`` into the
    folder ``out``: here, or with ``workers`` (a started :class:`PictureWorkers`) report.png in the
    first and the 3D picture and interactive view in the second, side by side; the page is put
    together here once both are done. As in the main process, a report.png failure raises and a 3D
    failure is a warning and a note of the page. On any exception (a signal too) the workers are
    stopped before it leaves, so that nothing writes into ``out`` while it is removed."""
    from . import report, report_html

    stations = fc.stations_columns
    png = (out / "report.png", stations, report.flow_profiles(fc.flow), fc.summary,
           fc.summary["machine_functions"]["synthetic"], fc.layout)
    extras = (out, fc.layout, stations, fc.summary, report_html.INTERACTIVE_3D)
    if workers is None:
        report.draw_report(*png)
        written, notes, warnings, view = report.draw_3d_and_view(*extras)
    else:
        try:
            workers.submit(0, report.draw_report, *png)
            workers.submit(1, report.draw_3d_and_view, *extras)
            workers.result(0)
            try:
                written, notes, warnings, view = workers.result(1)
            except WorkerDied as exc:           # as any 3D failure: a warning and a note, never fatal
                written, view = [], ""
                notes, warnings = report.no_3d(out, exc)
        except BaseException:
            workers.stop()
            raise
    for w in warnings:
        print(w, file=sys.stderr)
    report_html.write_report_html(out / "report.html", fc.summary, out, notes=notes, view=view)
