"""The resumable results file of a sweep: one CSV row per finished point, a signature."""
import csv
import io
import json
import os
from pathlib import Path

from ...run.config import ConfigError
from .grid import _fmt
from ...packaging.versions import file_digest
from .runners import RESULT_COLUMNS

META_VERSION = 2    # 2: the warnings column


class SweepMismatch(ConfigError):
    """``resume`` of a results file that belongs to another sweep (or to none)."""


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
    power, energy, impacts, peak, error, warnings = fields
    number = lambda text: float(text) if text else None  # noqa: E731
    return {"average_power_w": number(power), "energy_j": number(energy),
            "impacts": int(impacts) if impacts else None, "peak_voltage_v": number(peak),
            "error": error or None, "warnings": warnings or None}


def _meta_path(results_path: Path) -> Path:
    return results_path.with_name(results_path.name + ".meta.json")


def _signature(config_path: Path, axes, overrides: dict, fmu_spec: dict) -> dict:
    return {"config_sha256": file_digest(config_path),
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
