"""SIGINT and SIGTERM: how a command and a run are stopped (light to import: the CLI
installs its handler with it before its slow imports).

``interrupt_on_signals(what)`` is the CLI's one mechanism for SIGINT and SIGTERM: for the
whole command both raise ``Interrupted("<what> interrupted by SIGINT")`` where they land,
except inside ``stop_signals()``, which every loop over FMU steps runs under: there they only
set a flag that the loop checks between communication steps (``check``), so a stop never
lands inside an FMU's Python code (which would report "doStep failed") and what was
simulated is written.
"""
import multiprocessing
import signal
import threading
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT or SIGTERM: ``message`` says what and where; ``result`` what
    was simulated, written into ``folder`` (None: not written); ``run``: the run's label."""

    def __init__(self, message: str, result=None, run: str | None = None, folder=None):
        super().__init__(message)
        self.message, self.result, self.run, self.folder = message, result, run, folder

    def __str__(self):
        return self.message


class StopRequested(Exception):
    """Raised between communication steps after SIGINT/SIGTERM."""


def _installable() -> bool:
    """Signal handlers only in the main thread of the main process (sweep workers keep the
    default, so that they die with a SIGTERM)."""
    return (threading.current_thread() is threading.main_thread()
            and multiprocessing.parent_process() is None)


@contextmanager
def _handling(handler):
    """``handler`` for SIGINT and SIGTERM in the block, but for one the caller ignores (a
    background job of a shell without job control ignores SIGINT); the previous handlers
    after it."""
    if not _installable():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)
                if signal.getsignal(sig) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def worker_signals():
    """A worker process's signals (a pool initializer): Ctrl-C is the parent's to handle
    (it stops the workers), and SIGTERM ends the worker, as by default (a forked worker
    inherits the CLI's handler, and pools stop their workers with SIGTERM)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def stop_workers(pool):
    """Terminate a ProcessPoolExecutor's workers now (running tasks are not waited for)."""
    stop = getattr(pool, "terminate_workers", None)     # Python >= 3.14
    if stop is not None:
        stop()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


@contextmanager
def interrupt_on_signals(what: str):
    """SIGINT and SIGTERM raise ``Interrupted("<what> interrupted by SIG...")`` in the block
    (SIGTERM too: by default it kills the process without a word), wherever they land but
    inside ``stop_signals()``."""
    def handler(signum, frame):
        raise Interrupted(f"{what} interrupted by {signal.Signals(signum).name}")
    with _handling(handler):
        yield


@contextmanager
def stop_signals():
    """SIGINT/SIGTERM set a flag that ``check(time)`` turns into StopRequested.

    Installed only in the main thread of the main process (signal handlers must be; sweep
    workers keep the default, so that they die with a SIGTERM)."""
    state = {"signal": None}

    def check(time: float):
        if state["signal"] is not None:
            raise StopRequested(f"interrupted at t = {time:.6g} s")

    def handler(signum, frame):
        state["signal"] = signum

    with _handling(handler):
        yield check
