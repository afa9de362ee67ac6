"""Where sweep points run: local worker processes or a Dask cluster, each with its FMUs."""
import atexit
import hashlib
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from ...packaging.versions import file_digest
from ...run.config import ConfigError
from ...run.signals import stop_workers

RESULT_COLUMNS = ("average_power_w", "energy_j", "impacts", "peak_voltage_v", "error",
                  "warnings")


class SweepError(RuntimeError):
    """The sweep could not go on (a worker process died)."""


_local_fmus: dict = {}          # per process: spec digest -> usable folder
_sim_lock = threading.Lock()    # one simulation at a time per process


def _fmu_names() -> list[str]:
    from ...fmi.variables import FMUS
    return list(FMUS)


def _fmu_spec(fmu_dir: Path) -> dict:
    """The FMU folder and the hashes of its FMUs (what a worker checks it sees)."""
    fmu_dir = Path(fmu_dir)
    hashes = {name: file_digest(fmu_dir / f"{name}.fmu") for name in _fmu_names()}
    digest = hashlib.sha256(json.dumps(hashes, sort_keys=True).encode()).hexdigest()
    return {"dir": str(fmu_dir), "hashes": hashes, "digest": digest}


def _fmu_bytes(fmu_dir: Path) -> dict:
    return {name: (Path(fmu_dir) / f"{name}.fmu").read_bytes() for name in _fmu_names()}


def _worker_fmu_dir(spec: dict, blobs: dict | None) -> str:
    """The FMU folder on this worker: the master's when visible with the same bytes, else
    the broadcast bytes written once into a local temporary folder."""
    digest = spec["digest"]
    if digest in _local_fmus:
        return _local_fmus[digest]
    folder = Path(spec["dir"])
    try:
        visible = all(file_digest(folder / f"{name}.fmu") == sha
                      for name, sha in spec["hashes"].items())
    except OSError:
        visible = False
    if not visible:
        if not blobs:
            raise RuntimeError(f"the FMU folder {folder} is not visible on this worker")
        folder = Path(tempfile.gettempdir()) / f"piezofmu-fmus-{digest[:16]}"
        if not all((folder / f"{n}.fmu").is_file() and file_digest(folder / f"{n}.fmu") == sha
                   for n, sha in spec["hashes"].items()):
            folder.mkdir(parents=True, exist_ok=True)
            for name, data in blobs.items():
                part = folder / f"{name}.fmu.{os.getpid()}.part"
                part.write_bytes(data)
                os.replace(part, folder / f"{name}.fmu")
    _local_fmus[digest] = str(folder)
    return str(folder)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def run_point(config: dict, fmu_spec: dict, fmu_blobs: dict | None = None) -> dict:
    """Simulate one validated config; never raises: failures come back as ``error``."""
    out = dict.fromkeys(RESULT_COLUMNS)
    try:
        from ...run.simulation import simulate
        fmu_dir = _worker_fmu_dir(fmu_spec, fmu_blobs)
        with _sim_lock:
            result = simulate(config, fmu_dir=fmu_dir, progress=False)
        s = result.summary
        finite = lambda value: value if math.isfinite(value) else None  # noqa: E731
        out["average_power_w"] = finite(float(s["average_power_w"]))
        out["energy_j"] = finite(float(s["energy_j"]))
        out["impacts"] = int(s["impacts"])
        out["peak_voltage_v"] = finite(result.peak_voltage_after(0.0))
        out["error"] = _one_line(result.error) if result.error else None
        out["warnings"] = _one_line("; ".join(s["warnings"])) or None
    except BaseException as failure:  # noqa: BLE001 - recorded, the sweep goes on
        if isinstance(failure, (KeyboardInterrupt, SystemExit)):
            raise
        out["error"] = _one_line(f"{type(failure).__name__}: {failure}") or "failed"
    return out


def timed_point(config: dict, fmu_spec: dict, fmu_blobs: dict | None = None):
    """``run_point`` and when it ran: (outcome, (worker pid, start, end)), times in s of
    ``time.time()`` (one clock for all processes of the machine)."""
    start = time.time()
    outcome = run_point(config, fmu_spec, fmu_blobs)
    return outcome, (os.getpid(), start, time.time())


def _ignore_sigint(parent: int | None = None, warm_queue=None):
    """Worker initializer: Ctrl-C is the master's to handle (it stops the workers), SIGTERM
    ends the worker (the default); the
    worker dies with the master (pid ``parent``), however the master ends (SIGKILL too),
    and it ends without the interpreter's teardown (``_exit_without_teardown``). Then,
    with a ``warm_queue`` (``start_local``), its ``_warm_up``: once in each process,
    before any task."""
    from ...run.signals import worker_signals
    worker_signals()        # first: the imports below take a while, and a stop may come
    from multiprocessing import util
    from ...cosim import instance
    _die_with_parent(os.getppid() if parent is None else parent)
    atexit.register(_exit_without_teardown)
    # a forked worker ends by os._exit, without atexit: its FMU extractions go here
    util.Finalize(None, instance.remove_extractions, exitpriority=10)
    if warm_queue is not None:
        _warm_up(warm_queue)


def _exit_without_teardown():
    """The worker's last exit handler (registered first, run last: the FMU extractions are
    removed before it): flush and end the process. The interpreter's teardown of numpy,
    scipy and the loaded FMU libraries takes 0.1-0.2 s, which the master waits for at the
    end of every sweep; a process made by fork skips it too (os._exit). The pool reads no
    exit code of a worker it shut down."""
    logging = sys.modules.get("logging")
    if logging is not None:
        logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    os._exit(0)


_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int, poll_s: float = 0.5):
    """Linux: the kernel sends SIGKILL when the parent exits (prctl PR_SET_PDEATHSIG);
    everywhere: a daemon thread ends the process once the parent is gone (the parent's
    pid changes when it dies)."""
    import ctypes
    import signal
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    except (OSError, AttributeError):
        pass

    def watch():
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)
    if os.getppid() != parent:      # it died before the prctl took effect
        os._exit(1)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _warm_up(queue):
    """A local worker's start (``start_local``): import what a point needs, wait for the
    first point's config and the FMU folder (``warm_up``; None: nothing to warm) and, where
    the FMUs are built (never build them here), run that config for one step.
    The FMUs' extraction and loading (~0.1 s a process: unzip, model description, the
    bundled modules compiled and imported) and the physics' first-use costs then overlap
    the master's set-up (validating the other points, the FMU check, the results file)
    instead of the worker's first point. Never raises (an initializer that raises breaks
    the pool): a failure here is the point's to report."""
    try:
        from ...run import simulation
        job = queue.get()
        if job is None:
            return
        config, fmu_dir = job
        if not all((Path(fmu_dir) / f"{name}.fmu").is_file() for name in _fmu_names()):
            return
        short = {section: dict(values) for section, values in config.items()}
        # one step (not an output interval: that may be the whole run) loads the FMUs
        # and pays the run's first-use costs
        sim = short["simulation"]
        step = min(sim["output_interval_s"], sim["max_step_s"])
        sim.update(stop_time_s=step, output_interval_s=step)
        with _sim_lock:
            simulation.simulate(short, fmu_dir=fmu_dir, progress=False)
    except Exception:  # noqa: BLE001 - see above
        pass


def worker_start_method() -> str:
    """How local workers start: 'fork' where this process has nothing a fork could inherit
    wrongly (Linux, a single thread, no FMU loaded through ``cosim.instance``: pythonfmu's
    libraries hold objects of this interpreter), else 'spawn'. A forked worker starts in
    milliseconds with this process's imports; a spawned one imports numpy, scipy and fmpy
    again (0.3-0.5 s, most of a short sweep's serial part)."""
    # not imported, none loaded (and this process need not import fmpy to know it)
    instance = sys.modules.get(__name__.split(".")[0] + ".cosim.instance")
    if sys.platform.startswith("linux") and threading.active_count() == 1 \
            and not (instance is not None and instance.loaded_fmus()):
        return "fork"
    return "spawn"


def start_local(workers, points: int, fmu_dir=None):
    """Start the local worker processes (``worker_start_method``) of a sweep of ``points``
    points, now, before the points are validated: each starts with its ``_warm_up``, which
    waits for ``warm_up``. Pass the pool to ``warm_up``, ``_run_local``, then ``close_local``.
    Forked workers inherit what this process knows of ``fmu_dir``'s FMUs: they are checked
    whole here first (``fmu_is_usable``, as ``ensure_fmus`` checks them; nothing is built
    here), so that neither the workers nor the later ``ensure_fmus`` check them again."""
    import concurrent.futures as cf
    import multiprocessing
    from ...packaging.cache import fmu_is_usable
    count = max(1, min(int(workers or os.cpu_count() or 1), points))
    method = worker_start_method()
    if method == "fork" and fmu_dir is not None:
        for name in _fmu_names():
            fmu_is_usable(Path(fmu_dir) / f"{name}.fmu")
    context = multiprocessing.get_context(method)
    queue = context.SimpleQueue()       # passed at the workers' start (not picklable later)
    pool = cf.ProcessPoolExecutor(max_workers=count, initializer=_ignore_sigint,
                                  initargs=(os.getpid(), queue), mp_context=context)
    pool.piezofmu_warm_up = [queue, count]
    for _ in range(count):
        pool.submit(os.getpid)          # a process each (spawned while none is idle)
    return pool


def warm_up(pool, config: dict | None, fmu_dir=None):
    """Release the workers' ``_warm_up``: with the first point's ``config`` and ``fmu_dir``
    (or None: nothing to warm). Once per pool; later calls do nothing."""
    queue, count = pool.piezofmu_warm_up
    for _ in range(count):
        queue.put(None if config is None else (config, str(fmu_dir)))
    pool.piezofmu_warm_up[1] = 0


def close_local(pool, stop: bool):
    """Shut the workers down (again: no harm); ``stop``: end them at once (a failure, an
    interrupt, or no point to run). Workers still waiting for ``warm_up`` are released."""
    if stop:
        stop_workers(pool)
    warm_up(pool, None)
    pool.shutdown(wait=True, cancel_futures=True)


def _run_local(jobs, spec, pool, on_result):
    """On the local worker processes of ``start_local``."""
    import concurrent.futures as cf
    try:
        futures = {pool.submit(timed_point, config, spec): index for index, config in jobs}
        for future in cf.as_completed(futures):
            try:
                outcome, timing = future.result()
            except cf.process.BrokenProcessPool:
                raise SweepError("a sweep worker process died (a crash inside an FMU?); the "
                                 "finished points are saved: rerun with resume to go on") \
                    from None
            on_result(futures[future], outcome, timing)
    except BaseException:        # Ctrl-C and the like: the running points are abandoned
        stop_workers(pool)
        raise


def _run_dask(jobs, spec, scheduler, fmu_dir, on_result):
    """On a Dask cluster: ``scheduler`` is its address (or a ``distributed.Client``)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("a scheduler needs dask.distributed: pip install "
                          "'piezofmu[dask]'") from None
    own = not hasattr(scheduler, "submit")
    try:
        client = Client(scheduler, timeout=30) if own else scheduler
    except (OSError, ValueError, TypeError) as error:
        raise ConfigError(f"cannot connect to the dask scheduler {scheduler!r}: "
                          f"{_one_line(error)}") from None
    futures = []
    try:
        # one copy of the FMU files per worker, used only where the folder is not visible
        blobs = client.scatter([_fmu_bytes(fmu_dir)], broadcast=True)[0]
        index_of = {}
        for index, config in jobs:
            future = client.submit(timed_point, config, spec, blobs, pure=False,
                                   key=f"piezofmu-point-{index}-{os.urandom(6).hex()}")
            index_of[future.key] = index
            futures.append(future)
        for future in as_completed(futures):
            try:
                outcome, timing = future.result()
            except Exception as failure:  # the worker died while running it, and the like
                outcome, timing = dict.fromkeys(RESULT_COLUMNS), None
                outcome["error"] = _one_line(f"{type(failure).__name__}: {failure}")
            on_result(index_of[future.key], outcome, timing)
    finally:
        if futures:
            client.cancel(futures)
        if own:
            client.close()
