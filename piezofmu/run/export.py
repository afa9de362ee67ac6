"""A run's results out of its spool: ``results.h5`` (HDF5) and the CSV files.

Both are written chunk by chunk, so memory stays bounded however long the run.

HDF5 layout (``FORMAT``): groups ``timeseries``, ``impacts``, ``phases``, ``windows``, each
holding one 1-D dataset per column (gzip-compressed, chunked), every dataset with a ``unit``
attribute; ``timeseries/event`` and ``phases/phase`` are HDF5 enums (uint8). The root's
attributes hold ``format``, ``config`` and ``summary`` (JSON text), ``fingerprint`` (SHA-256
of the config and FMUs) and ``piezofmu_version``.

CSV: the headers are the column names (as in ``Result.timeseries``); the units of every
column of every CSV file are in the sidecar ``units.json``.
"""
import csv
import json
from pathlib import Path

import numpy as np

from .phases import PHASES
from .store import EVENTS, IMPACT_FIELDS, PHASE_FIELDS, WINDOW_FIELDS

FORMAT = "piezofmu results 1"
RESULTS_H5 = "results.h5"
TABLES = ("timeseries", "impacts", "phases", "windows")
#: rows per HDF5 chunk, and per block read from the spool: each chunk is written once, whole
CHUNK = 1 << 15
_LABELS = {("timeseries", "event"): EVENTS, ("phases", "phase"): PHASES}


def units(store) -> dict:
    """table -> column -> unit (None for labels)."""
    return {"timeseries": dict(store.units), "impacts": dict(IMPACT_FIELDS),
            "phases": dict(PHASE_FIELDS), "windows": dict(WINDOW_FIELDS)}


def write_hdf5(path, store, config: dict, summary: dict, stamp: dict) -> Path:
    """Write the store's tables and the run's metadata to ``path`` (HDF5)."""
    import h5py                 # here: a run without HDF5 output does not import it
    from .. import __version__
    path = Path(path)
    scratch = path.with_suffix(".h5.tmp")
    table_units = units(store)
    # no chunk cache: every chunk is written once, whole (h5py's default cache here held
    # ~90 MB for a 1e6-row run until the file was closed)
    with h5py.File(scratch, "w", rdcc_nbytes=0) as h5:
        h5.attrs.update({"format": FORMAT, "config": json.dumps(config),
                         "summary": json.dumps(summary), "fingerprint": json.dumps(stamp),
                         "piezofmu_version": __version__})
        for name in TABLES:
            table, group = store.tables[name], h5.create_group(name, track_order=True)
            if name == "timeseries" and not store.keep_rows:
                group.attrs["note"] = "statistics only: the rows were not kept"
            datasets = {}
            for field in table.dtype.names:
                labels = _LABELS.get((name, field))
                dtype = (h5py.enum_dtype({label: i for i, label in enumerate(labels)},
                                         basetype="u1") if labels else table.dtype[field])
                datasets[field] = group.create_dataset(
                    field, shape=(len(table),), maxshape=(None,), dtype=dtype,
                    compression="gzip", compression_opts=4, shuffle=True,
                    chunks=(min(max(len(table), 1), CHUNK),))
                unit = table_units[name].get(field)
                datasets[field].attrs["unit"] = unit if unit is not None else ""
            start = 0
            for chunk in table.chunks(CHUNK):
                for field, dataset in datasets.items():
                    dataset[start:start + len(chunk)] = chunk[field]
                start += len(chunk)
    scratch.replace(path)
    return path


def write_csv(out_dir, store) -> list[Path]:
    """timeseries.csv (when rows are kept), impacts.csv, phases.csv, windows.csv and the
    sidecar units.json; floats as Python writes them (shortest repr, round-trips)."""
    out, written = Path(out_dir), []
    for name in TABLES:
        table = store.tables[name]
        if name == "timeseries" and not store.keep_rows:
            continue
        labels = {f: np.array(_LABELS[(name, f)]) for f in table.dtype.names
                  if (name, f) in _LABELS}
        path = out / f"{name}.csv"
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(table.dtype.names)
            for chunk in table.chunks():
                columns = [labels[f][chunk[f]].tolist() if f in labels else chunk[f].tolist()
                           for f in table.dtype.names]
                writer.writerows(zip(*columns))
        written.append(path)
    sidecar = out / "units.json"       # the units of the files written, no other
    sidecar.write_text(json.dumps({f"{name}.csv": columns for name, columns
                                   in units(store).items()
                                   if out / f"{name}.csv" in written}, indent=1))
    return written + [sidecar]
