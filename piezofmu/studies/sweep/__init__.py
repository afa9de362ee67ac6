"""Parameter sweeps: one co-simulation per grid point, in parallel, resumable.

``run_sweep(config_path, axes, results_path)`` runs the config once for every point of the
grid spanned by ``axes`` (a list of ``(dotted_key, values)``; the product of the axes, the
first axis outermost, so point ``i`` of a 2-D grid is ``(a[i // n2], b[i % n2])``).

* Every point's config is validated before any work, so a bad key or value fails at once
  with the ``ConfigError`` naming the key.
* Points run on local worker processes (``ProcessPoolExecutor``: never threads, FMUs in
  one process share its interpreter; forked where this process has loaded no FMU and runs
  one thread, else spawned, ``runners.worker_start_method``), or on an existing Dask
  cluster (``scheduler='tcp://HOST:PORT'``).
  Local workers start as soon as the options are checked, and run the first point's
  config for one step once it is valid (``runners._warm_up``: imports, the
  FMUs' extraction and loading), while this process validates the other points, checks
  the FMUs and sets up the results file (a config found bad then stops them before any
  point runs); a worker ends without the interpreter's teardown. The
  FMUs are built once (``ensure_fmus``) before dispatching. Dask workers use the FMU
  folder when they see it with the same bytes; otherwise the FMU files are broadcast to the
  workers, which write them into a local temporary folder. Dask workers must have piezofmu
  (same version) and its dependencies installed, and should run one thread each
  (``nthreads=1``); simulations inside one worker process are serialized by a lock anyway.
* Every finished point is appended to the results CSV at once (flushed, fsync), so an
  interrupted sweep loses nothing. ``resume=True`` keeps the rows already in the file and
  computes only the missing points; the file's sidecar ``<results>.meta.json`` holds the
  sweep signature (config file hash, overrides, axes, FMU hash) and a resume of a different
  sweep is refused. Failed points (an FMU error or an exception) are recorded with their
  error text and count as done: resuming does not retry them (delete their rows to retry).
* At the end the file is rewritten sorted by point index; floats are written with ``repr``,
  so an interrupted-then-resumed sweep gives the same bytes as an uninterrupted one.

Columns: ``index``, the axis keys, ``average_power_w``, ``energy_j``, ``impacts``,
``peak_voltage_v`` (max |piezo.voltage| over the run's recorded rows), ``error`` (empty
when the point ran to the end) and ``warnings`` (the run's ``summary.json`` warnings, joined
by "; ": an open energy ledger, ``backward_coupling = false``, a suspect step). Values of a
failed run are what was simulated until the failure (empty when nothing was).
"""
import json
import math
import os
import sys
from pathlib import Path

from ...run.config import ConfigError, load_config, read_toml
from ...run.outputs import FolderLock
from .grid import _check_key, _plain, axis_values, grid_points, normalize_axes
from .plots import plot_sweep
from .runners import (RESULT_COLUMNS, SweepError, _fmu_spec, _run_dask, _run_local,
                      close_local, run_point, start_local, warm_up)
from .store import (META_VERSION, SweepMismatch, _atomic_write, _header, _line, _meta_path,
                    _read_existing, _row_fields, _signature)

__all__ = ["run_sweep", "axis_values", "grid_points", "normalize_axes", "plot_sweep",
           "run_point", "RESULT_COLUMNS", "SweepError", "SweepMismatch", "META_VERSION"]


def run_sweep(config_path, axes, results_path, *, overrides=None, workers=None,
              scheduler=None, resume=False, progress=True, fmu_dir=None,
              timings=None, max_output_gb=None) -> list[dict]:
    """Run the config at every point of the grid of ``axes``; rows sorted by index.

    ``axes``: ``[(dotted_key, values), ...]`` (any key of the config schema); ``overrides``:
    ``{dotted_key: value}`` for every point. ``workers``: local processes (default the
    number of CPUs); ``scheduler``: a Dask scheduler address (or a ``distributed.Client``)
    to run on instead. ``resume``: keep the rows already in ``results_path`` (refused when
    it belongs to another sweep); without it an existing file is replaced. ``progress``: a
    tqdm bar over the points when stderr is a terminal. ``timings``: a list to which
    ``{"index", "pid", "start", "end"}`` of every computed point is appended, as the worker
    process ``pid`` measured it (``time.time()``, s; not for a point whose worker died).
    ``max_output_gb``: the limit on the results file (default 1 GB,
    ``run.guards.check_sweep_size``): a grid of more points is refused before any work.

    Each row: ``index``, the axis keys with their values, ``average_power_w``, ``energy_j``,
    ``impacts``, ``peak_voltage_v``, ``error`` (None when the point ran to the end) and
    ``warnings``.
    Raises ConfigError (a bad key or value, naming it; a resume of another sweep) before
    any point runs; SweepError when a local worker process dies. The folder of
    ``results_path`` is locked for the sweep (``run.outputs.FolderLock``): a second sweep
    into it is refused (ConfigError) while the first runs.
    """
    from ...packaging.cache import ensure_fmus, use_folder
    config_path, results_path = Path(config_path), Path(results_path)
    overrides, axes, points = _validated(axes, overrides, workers, max_output_gb)
    folder = use_folder(fmu_dir)    # held before the workers start: they use it too
    # the workers start now: their imports overlap the validation of the points
    pool = None if scheduler is not None else start_local(workers, len(points), folder)
    ran = False
    try:
        raw = read_toml(config_path)        # parsed once, validated per point
        configs = [load_config(config_path, {**overrides, **points[0]}, raw)]
        if pool is not None:    # they load the FMUs on the first point (runners._warm_up)
            warm_up(pool, configs[0], folder)
        configs += [load_config(config_path, {**overrides, **point}, raw)
                    for point in points[1:]]
        fmu_dir = ensure_fmus(fmu_dir)
        results_path.parent.mkdir(parents=True, exist_ok=True)
        with FolderLock(results_path.parent):
            rows = _sweep(config_path, axes, results_path, overrides, points, configs,
                          fmu_dir, pool=pool, scheduler=scheduler, resume=resume,
                          progress=progress, timings=timings)
        ran = True
        return rows
    finally:
        if pool is not None:
            close_local(pool, stop=not ran)


def _validated(axes, overrides, workers, max_output_gb=None):
    """(overrides, axes, points): the options checked, the grid's size too (before its
    points are made) (ConfigError)."""
    from ...run.guards import check_sweep_size
    overrides = {key: _plain(value) for key, value in (overrides or {}).items()}
    for key in overrides:
        _check_key(key, "an override")
    axes = normalize_axes(axes)
    check_sweep_size(math.prod(len(values) for _, values in axes), max_output_gb)
    swept = {key for key, _ in axes} & set(overrides)
    if swept:
        raise ConfigError(f"{sorted(swept)[0]} is both swept and overridden")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    return overrides, axes, grid_points(axes)


def _sweep(config_path, axes, results_path, overrides, points, configs, fmu_dir, *, pool,
           scheduler, resume, progress, timings) -> list[dict]:
    spec = _fmu_spec(fmu_dir)
    signature = _signature(config_path, axes, overrides, spec)
    meta_path = _meta_path(results_path)
    done = {}
    if resume and results_path.exists():
        done = _read_existing(results_path, axes, points, signature)
        meta = json.loads(meta_path.read_text())
    else:
        meta = {"version": META_VERSION, "config": str(config_path), "signature": signature,
                "points": len(points), "history": []}
    # the file as it stands (whole rows only), then appends
    _atomic_write(results_path, "".join(_line(f) for f in
                                        [_header(axes), *(_row_fields(done[i], axes)
                                                          for i in sorted(done))]))
    meta["history"].append({"skipped": len(done), "computed": 0, "complete": False})
    _atomic_write(meta_path, json.dumps(meta, indent=2) + "\n")

    jobs = [(i, configs[i]) for i in range(len(points)) if i not in done]
    bar = None
    if progress and jobs and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=len(points), initial=len(done), unit="point", desc="sweep",
                   file=sys.stderr)
    handle = open(results_path, "a", newline="")
    computed = 0

    def on_result(index, outcome, timing=None):
        nonlocal computed
        if timings is not None and timing is not None:
            pid, start, end = timing
            timings.append({"index": index, "pid": pid, "start": start, "end": end})
        row = {"index": index, **points[index], **outcome}
        handle.write(_line(_row_fields(row, axes)))
        handle.flush()
        os.fsync(handle.fileno())
        done[index] = row
        computed += 1
        if bar is not None:
            bar.update(1)
            if row["error"]:
                bar.write(f"point {index}: {row['error']}")

    try:
        if pool is not None and not jobs:
            close_local(pool, stop=True)         # nothing to run: not even the warm-up
        if jobs and scheduler is None:
            _run_local(jobs, spec, pool, on_result)
        elif jobs:
            _run_dask(jobs, spec, scheduler, fmu_dir, on_result)
    finally:
        handle.close()
        if bar is not None:
            bar.close()
        meta["history"][-1]["computed"] = computed
        _atomic_write(meta_path, json.dumps(meta, indent=2) + "\n")

    rows = [done[i] for i in sorted(done)]
    _atomic_write(results_path, "".join(_line(f) for f in
                                        [_header(axes), *(_row_fields(r, axes) for r in rows)]))
    meta["history"][-1]["complete"] = len(rows) == len(points)
    _atomic_write(meta_path, json.dumps(meta, indent=2) + "\n")
    return rows
