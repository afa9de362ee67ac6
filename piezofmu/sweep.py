"""Parameter sweeps: one co-simulation per grid point, in parallel, resumable.

``run_sweep(config_path, axes, results_path)`` runs the config once for every point of the
grid spanned by ``axes`` (a list of ``(dotted_key, values)``; the product of the axes, the
first axis outermost, so point ``i`` of a 2-D grid is ``(a[i // n2], b[i % n2])``).

* Every point's config is validated before any work, so a bad key or value fails at once
  with the ``ConfigError`` naming the key.
* Points run on local worker processes (``ProcessPoolExecutor``, 'spawn' context: never
  threads, FMUs in one process share its interpreter, and never a fork of a process that
  loaded pythonfmu FMUs), or on an existing Dask cluster (``scheduler='tcp://HOST:PORT'``).
  The FMUs are built once (``ensure_fmus``) before dispatching. Dask workers use the FMU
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
``peak_voltage_v`` (max |piezo.voltage| over the run's recorded rows) and ``error`` (empty
when the point ran to the end). Values of a failed run are what was simulated until the
failure (empty when nothing was).
"""
import argparse
import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import tempfile
import threading
from pathlib import Path

from .config import SCHEMA, ConfigError, load_config

RESULT_COLUMNS = ("average_power_w", "energy_j", "impacts", "peak_voltage_v", "error")
META_VERSION = 1


class SweepError(RuntimeError):
    """The sweep could not go on (a worker process died)."""


class SweepMismatch(ConfigError):
    """``resume`` of a results file that belongs to another sweep (or to none)."""


# ----------------------------------------------------------------------------- grid

def _plain(value):
    """numpy scalars to Python ones (repr of np.float64 is not a plain number)."""
    return value.item() if hasattr(value, "item") and not isinstance(value, (str, bytes)) \
        else value


def _fmt(value) -> str:
    """The one text form of a value in the results file (floats by repr: exact)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _check_key(key, what="sweep axis"):
    if not isinstance(key, str) or "." not in key:
        raise ConfigError(f"{what} must be a dotted config key section.key, got {key!r}")
    section, _, name = key.partition(".")
    if section not in SCHEMA or name not in SCHEMA[section]:
        raise ConfigError(f"unknown key {key}")


def normalize_axes(axes) -> list[tuple[str, list]]:
    """Check the axes (keys known, values given, no repeats) and return plain lists."""
    out, seen = [], set()
    if not axes:
        raise ConfigError("a sweep needs at least one axis")
    for axis in axes:
        try:
            key, values = axis
        except (TypeError, ValueError):
            raise ConfigError(f"a sweep axis is (key, values), got {axis!r}") from None
        _check_key(key)
        if key in seen:
            raise ConfigError(f"{key} is swept twice")
        seen.add(key)
        values = [_plain(v) for v in values]
        if not values:
            raise ConfigError(f"{key}: no values to sweep")
        texts = [_fmt(v) for v in values]
        if len(set(texts)) != len(texts):
            raise ConfigError(f"{key}: repeated values in the sweep")
        out.append((key, values))
    return out


def grid_points(axes) -> list[dict]:
    """The points of the grid, in index order (first axis outermost)."""
    keys = [key for key, _ in axes]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in axes))]


def axis_values(start, stop, points, log=False, key="axis") -> list[float]:
    """``points`` values from ``start`` to ``stop`` (both included), linear or geometric."""
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ConfigError(f"{key}: the number of points must be an integer >= 1, got {points!r}")
    try:
        start, stop = float(start), float(stop)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: the range must be numbers, got {start!r} to {stop!r}") \
            from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ConfigError(f"{key}: the range must be finite, got {start!r} to {stop!r}")
    if points == 1:
        if start != stop:
            raise ConfigError(f"{key}: one point needs --from equal to --to "
                              f"(got {start!r} to {stop!r})")
        return [start]
    if start == stop:
        raise ConfigError(f"{key}: empty range {start!r} to {stop!r} for {points} points")
    if log:
        if start <= 0 or stop <= 0:
            raise ConfigError(f"{key}: a log range needs positive ends, got {start!r} to "
                              f"{stop!r}")
        a, b = math.log(start), math.log(stop)
        values = [math.exp(a + (b - a) * i / (points - 1)) for i in range(points)]
    else:
        values = [start + (stop - start) * i / (points - 1) for i in range(points)]
    values[0], values[-1] = start, stop
    return values


# ----------------------------------------------------------------------------- FMUs on workers

_local_fmus: dict = {}          # per process: spec digest -> usable folder
_sim_lock = threading.Lock()    # one simulation at a time per process


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _fmu_names() -> list[str]:
    from .fmu_build import FMUS
    return list(FMUS)


def _fmu_spec(fmu_dir: Path) -> dict:
    """The FMU folder and the hashes of its FMUs (what a worker checks it sees)."""
    fmu_dir = Path(fmu_dir)
    hashes = {name: _sha256(fmu_dir / f"{name}.fmu") for name in _fmu_names()}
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
        visible = all(_sha256(folder / f"{name}.fmu") == sha
                      for name, sha in spec["hashes"].items())
    except OSError:
        visible = False
    if not visible:
        if not blobs:
            raise RuntimeError(f"the FMU folder {folder} is not visible on this worker")
        folder = Path(tempfile.gettempdir()) / f"piezofmu-fmus-{digest[:16]}"
        if not all((folder / f"{n}.fmu").is_file() and _sha256(folder / f"{n}.fmu") == sha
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
        from .simulate import simulate
        fmu_dir = _worker_fmu_dir(fmu_spec, fmu_blobs)
        with _sim_lock:
            result = simulate(config, fmu_dir=fmu_dir, progress=False)
        s = result.summary
        out["average_power_w"] = float(s["average_power_w"])
        out["energy_j"] = float(s["energy_j"])
        out["impacts"] = int(s["impacts"])
        volts = [abs(row["piezo.voltage"]) for row in result.rows if "piezo.voltage" in row]
        out["peak_voltage_v"] = float(max(volts)) if volts else None
        out["error"] = _one_line(result.error) if result.error else None
    except BaseException as failure:  # noqa: BLE001 - recorded, the sweep goes on
        if isinstance(failure, (KeyboardInterrupt, SystemExit)):
            raise
        out["error"] = _one_line(f"{type(failure).__name__}: {failure}") or "failed"
    return out


# ----------------------------------------------------------------------------- results file

def _header(axes) -> list[str]:
    return ["index", *(key for key, _ in axes), *RESULT_COLUMNS]


def _line(fields) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(fields)
    return buffer.getvalue()


def _row_fields(row, axes) -> list[str]:
    return [_fmt(row["index"]), *(_fmt(row[key]) for key, _ in axes),
            *(_fmt(row[c]) for c in RESULT_COLUMNS)]


def _parse_result(fields: list[str]) -> dict:
    power, energy, impacts, peak, error = fields
    number = lambda text: float(text) if text else None  # noqa: E731
    return {"average_power_w": number(power), "energy_j": number(energy),
            "impacts": int(impacts) if impacts else None, "peak_voltage_v": number(peak),
            "error": error or None}


def _meta_path(results_path: Path) -> Path:
    return results_path.with_name(results_path.name + ".meta.json")


def _signature(config_path: Path, axes, overrides: dict, fmu_spec: dict) -> dict:
    return {"config_sha256": _sha256(config_path),
            "overrides": {k: _fmt(v) for k, v in sorted(overrides.items())},
            "axes": [[key, [_fmt(v) for v in values]] for key, values in axes],
            "fmu_sha256": fmu_spec["digest"],
            "columns": _header(axes)}


def _atomic_write(path: Path, text: str):
    part = path.with_name(f".{path.name}.{os.getpid()}.part")
    with open(part, "w", newline="") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(part, path)


def _read_existing(results_path: Path, axes, points, signature) -> dict:
    """Rows already in the results file of this sweep, by index; refuses another sweep's."""
    meta_path = _meta_path(results_path)
    if not meta_path.exists():
        raise SweepMismatch(f"cannot resume {results_path}: no sweep signature {meta_path.name} "
                         f"next to it (not written by a sweep?)")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as error:
        raise SweepMismatch(f"cannot resume: {meta_path} unreadable: {error}") from None
    theirs = meta.get("signature", {})
    if theirs != signature:
        what = [name for name in ("config_sha256", "overrides", "axes", "fmu_sha256",
                                  "columns") if theirs.get(name) != signature.get(name)]
        labels = {"config_sha256": "the config file", "overrides": "the --set overrides",
                  "axes": "the axes", "fmu_sha256": "the FMUs", "columns": "the columns"}
        raise SweepMismatch(f"cannot resume {results_path}: it belongs to a different sweep "
                         f"({', '.join(labels[w] for w in what)} differ)")
    text = results_path.read_text()
    if not text.endswith("\n"):          # a line cut by a kill while writing: not a row
        text = text[:text.rfind("\n") + 1]
    lines = list(csv.reader(io.StringIO(text)))
    header = _header(axes)
    if not lines:
        return {}
    if lines[0] != header:
        raise SweepMismatch(f"cannot resume {results_path}: header {lines[0]} is not {header}")
    done = {}
    for number, fields in enumerate(lines[1:], start=2):
        try:
            if len(fields) != len(header):
                raise ValueError(f"{len(fields)} fields, expected {len(header)}")
            index = int(fields[0])
            if not 0 <= index < len(points):
                raise ValueError(f"point index {index} outside 0..{len(points) - 1}")
            point = points[index]
            given = fields[1:1 + len(axes)]
            expected = [_fmt(point[key]) for key, _ in axes]
            if given != expected:
                raise ValueError(f"point {index} has axis values {given}, expected {expected}")
            row = {"index": index, **point, **_parse_result(fields[1 + len(axes):])}
        except ValueError as error:
            raise SweepMismatch(f"cannot resume {results_path}, line {number}: {error}") from None
        done.setdefault(index, row)
    return done


# ----------------------------------------------------------------------------- executors

def _ignore_sigint():
    """Worker initializer: Ctrl-C is the master's to handle (it stops the workers)."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_workers(pool):
    stop = getattr(pool, "terminate_workers", None)     # Python >= 3.14
    if stop is not None:
        stop()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


def _run_local(jobs, spec, workers, on_result):
    """On fresh local processes ('spawn': nothing of this process, FMUs included, is
    inherited)."""
    import concurrent.futures as cf
    import multiprocessing
    workers = max(1, min(int(workers or os.cpu_count() or 1), len(jobs)))
    pool = cf.ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint,
                                  mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = {pool.submit(run_point, config, spec): index for index, config in jobs}
        for future in cf.as_completed(futures):
            try:
                outcome = future.result()
            except cf.process.BrokenProcessPool:
                raise SweepError("a sweep worker process died (a crash inside an FMU?); the "
                                 "finished points are saved: rerun with resume to go on") \
                    from None
            on_result(futures[future], outcome)
    except BaseException:        # Ctrl-C and the like: the running points are abandoned
        _stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
            future = client.submit(run_point, config, spec, blobs, pure=False,
                                   key=f"piezofmu-point-{index}-{os.urandom(6).hex()}")
            index_of[future.key] = index
            futures.append(future)
        for future in as_completed(futures):
            try:
                outcome = future.result()
            except Exception as failure:  # the worker died while running it, and the like
                outcome = dict.fromkeys(RESULT_COLUMNS)
                outcome["error"] = _one_line(f"{type(failure).__name__}: {failure}")
            on_result(index_of[future.key], outcome)
    finally:
        if futures:
            client.cancel(futures)
        if own:
            client.close()


# ----------------------------------------------------------------------------- the sweep

def run_sweep(config_path, axes, results_path, *, overrides=None, workers=None,
              scheduler=None, resume=False, progress=True, fmu_dir=None) -> list[dict]:
    """Run the config at every point of the grid of ``axes``; rows sorted by index.

    ``axes``: ``[(dotted_key, values), ...]`` (any key of the config schema); ``overrides``:
    ``{dotted_key: value}`` for every point. ``workers``: local processes (default the
    number of CPUs); ``scheduler``: a Dask scheduler address (or a ``distributed.Client``)
    to run on instead. ``resume``: keep the rows already in ``results_path`` (refused when
    it belongs to another sweep); without it an existing file is replaced. ``progress``: a
    tqdm bar over the points when stderr is a terminal.

    Each row: ``index``, the axis keys with their values, ``average_power_w``, ``energy_j``,
    ``impacts``, ``peak_voltage_v`` and ``error`` (None when the point ran to the end).
    Raises ConfigError (a bad key or value, naming it; a resume of another sweep) before
    any point runs; SweepError when a local worker process dies.
    """
    from .simulate import ensure_fmus
    config_path, results_path = Path(config_path), Path(results_path)
    overrides = {key: _plain(value) for key, value in (overrides or {}).items()}
    for key in overrides:
        _check_key(key, "an override")
    axes = normalize_axes(axes)
    swept = {key for key, _ in axes} & set(overrides)
    if swept:
        raise ConfigError(f"{sorted(swept)[0]} is both swept and overridden")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    points = grid_points(axes)
    configs = [load_config(config_path, {**overrides, **point}) for point in points]

    fmu_dir = ensure_fmus(fmu_dir)
    spec = _fmu_spec(fmu_dir)
    signature = _signature(config_path, axes, overrides, spec)
    meta_path = _meta_path(results_path)
    results_path.parent.mkdir(parents=True, exist_ok=True)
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

    def on_result(index, outcome):
        nonlocal computed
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
        if jobs and scheduler is None:
            _run_local(jobs, spec, workers, on_result)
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


# ----------------------------------------------------------------------------- plots

def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _geometric(values) -> bool:
    """Positive values evenly spaced in log (and not in linear): drawn on a log axis."""
    if not _numeric(values) or len(values) < 3 or min(values) <= 0:
        return False
    v = sorted(values)
    steps = [b - a for a, b in zip(v, v[1:])]
    ratios = [math.log(b / a) for a, b in zip(v, v[1:])]
    close = lambda xs: max(xs) - min(xs) <= 1e-6 * max(abs(x) for x in xs)  # noqa: E731
    return close(ratios) and not close(steps)


def _edges(centers: list[float], log: bool) -> list[float]:
    """Cell edges around sorted cell centers (midpoints; geometric midpoints on log)."""
    c = [math.log(x) for x in centers] if log else list(centers)
    if len(c) == 1:
        e = [c[0] - 0.5, c[0] + 0.5] if not log else [c[0] - 0.1, c[0] + 0.1]
    else:
        mids = [(a + b) / 2 for a, b in zip(c, c[1:])]
        e = [c[0] - (mids[0] - c[0]), *mids, c[-1] + (c[-1] - mids[-1])]
    return [math.exp(x) for x in e] if log else e


def _save(fig, out_dir: Path, stem: str) -> list[Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1], metadata={"Date": None})
    return paths


def plot_sweep(rows, axes, out_dir) -> list[Path]:
    """Plot a 1-D sweep (average power on log y, impacts) or a 2-D one (heat map of average
    power, log colors); writes sweep.png/svg or sweep_heatmap.png/svg into ``out_dir``.
    Failed points and points without positive power are left out (blank cells)."""
    from matplotlib.figure import Figure   # Agg canvas, no pyplot state
    axes = normalize_axes(axes)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    by_index = {row["index"]: row for row in rows}

    def power(index):
        row = by_index.get(index)
        if row is None or row.get("error") or row.get("average_power_w") is None:
            return None
        return row["average_power_w"] if row["average_power_w"] > 0 else None

    failed = sum(1 for row in rows if row.get("error"))
    note = f" ({failed} failed point{'s' if failed != 1 else ''} left out)" if failed else ""
    if len(axes) == 1:
        key, values = axes[0]
        x = values if _numeric(values) else [_fmt(v) for v in values]
        fig = Figure(figsize=(6.4, 6.0), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True)
        shown = [(x[i], power(i)) for i in range(len(values)) if power(i) is not None]
        if shown:
            top.plot(*zip(*shown), "o-", color="C0")
        top.set_yscale("log")
        top.set_ylabel("average power (W)")
        top.set_title(f"sweep over {key}{note}")
        counted = [(x[i], by_index[i]["impacts"]) for i in range(len(values))
                   if i in by_index and not by_index[i].get("error")
                   and by_index[i].get("impacts") is not None]
        if counted:
            bottom.plot(*zip(*counted), "s-", color="C1")
        bottom.set_ylabel("impacts")
        bottom.set_xlabel(key)
        if _geometric(values):
            bottom.set_xscale("log")
        for ax in (top, bottom):
            ax.grid(True, which="both", alpha=0.3)
        return _save(fig, out_dir, "sweep")
    if len(axes) == 2:
        from matplotlib.colors import LogNorm
        import numpy as np
        (key1, v1), (key2, v2) = axes
        n2 = len(v2)
        grid = np.full((len(v2), len(v1)), np.nan)
        for index in range(len(v1) * n2):
            p = power(index)
            if p is not None:
                grid[index % n2, index // n2] = p

        def coordinates(values):
            if _numeric(values):
                order = sorted(range(len(values)), key=lambda i: values[i])
                log = _geometric(values) or (min(values) > 0 and len(values) == 2
                                             and max(values) / min(values) >= 10)
                return order, _edges([values[i] for i in order], log), log, None
            order = list(range(len(values)))
            return order, [i - 0.5 for i in range(len(values) + 1)], False, \
                [_fmt(v) for v in values]

        o1, e1, log1, labels1 = coordinates(v1)
        o2, e2, log2, labels2 = coordinates(v2)
        grid = grid[np.ix_(o2, o1)]
        fig = Figure(figsize=(6.4, 5.0), layout="constrained")
        ax = fig.subplots()
        data = np.ma.masked_invalid(grid)
        if data.count():
            mesh = ax.pcolormesh(e1, e2, data, shading="flat", cmap="viridis",
                                 norm=LogNorm(vmin=data.min(), vmax=max(data.max(),
                                                                         data.min() * 1.0001)))
            fig.colorbar(mesh, ax=ax, label="average power (W)")
        else:
            ax.set_xlim(e1[0], e1[-1])
            ax.set_ylim(e2[0], e2[-1])
            ax.text(0.5, 0.5, "no point with positive power", transform=ax.transAxes,
                    ha="center", va="center")
        for log, labels, scale, ticks, tick_labels in (
                (log1, labels1, ax.set_xscale, ax.set_xticks, ax.set_xticklabels),
                (log2, labels2, ax.set_yscale, ax.set_yticks, ax.set_yticklabels)):
            if log:
                scale("log")
            if labels is not None:
                ticks(range(len(labels)))
                tick_labels(labels)
        ax.set_xlabel(key1)
        ax.set_ylabel(key2)
        ax.set_title(f"average power{note}")
        return _save(fig, out_dir, "sweep_heatmap")
    raise ValueError(f"plot_sweep draws 1-D and 2-D sweeps, got {len(axes)} axes")


# ----------------------------------------------------------------------------- command line

def _number(text, what):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} expects a number, got {text!r}") from None
    return value


def _count(text, what):
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} expects an integer, got {text!r}") from None
    if value < 1:
        raise ConfigError(f"{what} must be >= 1, got {value}")
    return value


def _axes_from_args(args) -> list:
    axes = [(args.param, axis_values(_number(args.start, "--from"), _number(args.stop, "--to"),
                                     _count(args.points, "--points"), args.log, args.param))]
    second = (args.start2, args.stop2, args.points2)
    if args.param2 is None:
        if any(value is not None for value in second):
            raise ConfigError("--from2/--to2/--points2 need --param2")
    else:
        missing = [flag for flag, value in zip(("--from2", "--to2", "--points2"), second)
                   if value is None]
        if missing:
            raise ConfigError(f"--param2 needs {', '.join(missing)}")
        axes.append((args.param2, axis_values(_number(args.start2, "--from2"),
                                              _number(args.stop2, "--to2"),
                                              _count(args.points2, "--points2"), args.log,
                                              args.param2)))
    for key, _ in axes:
        _check_key(key, "--param")
    return axes


def cmd_sweep(args) -> int:
    """The ``sweep`` command; bad input raises ConfigError (exit code 2 in the CLI)."""
    from .cli import _overrides
    quiet = getattr(args, "quiet", False)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    axes = _axes_from_args(args)
    results = args.out / "sweep.csv"
    overrides = _overrides(getattr(args, "set", None))
    try:
        rows = run_sweep(args.config, axes, results, overrides=overrides,
                         workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                         progress=not quiet, fmu_dir=args.fmu_dir)
    except KeyboardInterrupt:
        print(f"piezofmu: interrupted; the finished points are in {results} (go on with "
              f"--resume)", file=sys.stderr)
        return 130
    plots = plot_sweep(rows, axes, args.out)
    failed = [row for row in rows if row["error"]]
    if not quiet:
        good = [row for row in rows if not row["error"] and row["average_power_w"] is not None]
        if good:
            best = max(good, key=lambda row: row["average_power_w"])
            where = ", ".join(f"{key} = {best[key]!r}" for key, _ in axes)
            print(f"best: {best['average_power_w']:.6g} W at {where}")
        print(f"{len(rows)} points in {results}")
        for path in plots:
            print(path)
    if failed:
        print(f"piezofmu: warning: {len(failed)} of {len(rows)} points failed (see the error "
              f"column of {results}); first: point {failed[0]['index']}: {failed[0]['error']}",
              file=sys.stderr)
    return 0


def add_sweep_command(subparsers, parents=None):
    """Register ``sweep`` on an argparse subparsers object; runs through ``args.run``.

    ``parents``: the main CLI's shared option parsers (-q/--quiet and --set); without them
    the command adds those two options itself."""
    if parents is None:
        own = argparse.ArgumentParser(add_help=False)
        own.add_argument("-q", "--quiet", action="store_true",
                         help="print only errors; no progress bar")
        own.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                         help="override a config value for every point (repeatable)")
        parents = [own]
    s = subparsers.add_parser(
        "sweep", parents=list(parents),
        help="run a config over a 1-D or 2-D grid of parameter values",
        description="Run CONFIG at every point of a grid of one or two config keys, in "
                    "parallel, writing OUT/sweep.csv (one row per point, appended as they "
                    "finish, sorted at the end) and the plots. --resume continues an "
                    "interrupted sweep in the same OUT.")
    s.add_argument("config", type=Path)
    s.add_argument("--param", required=True, metavar="KEY",
                   help="dotted config key to sweep, e.g. excitation.frequency_hz")
    s.add_argument("--from", dest="start", required=True, metavar="A", help="first value")
    s.add_argument("--to", dest="stop", required=True, metavar="B", help="last value")
    s.add_argument("--points", required=True, metavar="N", help="number of values (>= 1)")
    s.add_argument("--param2", default=None, metavar="KEY", help="second key (2-D grid)")
    s.add_argument("--from2", dest="start2", default=None, metavar="A")
    s.add_argument("--to2", dest="stop2", default=None, metavar="B")
    s.add_argument("--points2", default=None, metavar="N")
    s.add_argument("--log", action="store_true", help="geometric spacing (every axis)")
    s.add_argument("--out", type=Path, default=Path("out") / "sweep",
                   help="folder for sweep.csv and the plots (default out/sweep)")
    s.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of CPUs)")
    s.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask cluster instead of local processes")
    s.add_argument("--resume", action="store_true",
                   help="keep the points already in OUT/sweep.csv, run only the missing")
    s.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of built FMUs (default: a cache, built when missing)")
    s.set_defaults(run=cmd_sweep)
    return s


def main(argv=None) -> int:
    """``python -m piezofmu.sweep CONFIG --param KEY ...`` (the ``sweep`` command alone)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] != ["sweep"]:
        argv = ["sweep", *argv]
    p = argparse.ArgumentParser(prog="python -m piezofmu.sweep")
    add_sweep_command(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(argv)
    try:
        return args.run(args)
    except ConfigError as error:
        print(f"piezofmu: error: {error}", file=sys.stderr)
        return 2
    except SweepError as error:
        print(f"piezofmu: error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
