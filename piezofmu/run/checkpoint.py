"""Checkpoints of a run, and resuming from them.

A checkpoint, ``DIR/spool/checkpoint.json``, holds between two communication steps the
master's state (``Master.get_state``), every FMU's serialized state
(``fmi2SerializeFMUstate``, base64) with its time, the record counts of the spool tables
and the states of the observers digesting the rows. It is written every
``checkpoint_interval_s`` of simulated time and every ``checkpoint_wall_s`` of wall time,
atomically (a new file replaces the old one), after the tables are flushed and synced, so a
run killed at any moment leaves a checkpoint whose tables are complete on disk. Its
fingerprint (the config and the FMU files, by SHA-256) must match the resuming run's.
"""
import base64
import hashlib
import json
import os
import time as wallclock
from pathlib import Path

from ..packaging.versions import file_digest
from .config import ConfigError
from .store import SPOOL

CHECKPOINT = "checkpoint.json"
FORMAT = "piezofmu checkpoint 2"   # 2: the master keeps earlier points of a free flight
#: config keys that may differ between a run and its resumption (they change no result)
FREE_KEYS = ("checkpoint_interval_s", "checkpoint_wall_s")


class CheckpointError(ConfigError):
    """A checkpoint that cannot be resumed (another config or FMU build, or damaged)."""


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def fingerprint(config: dict, fmu_paths: dict) -> dict:
    """SHA-256 of the config (checkpoint timing aside; with a record file, of its bytes too)
    and of each FMU file (by name)."""
    kept = {section: {k: v for k, v in keys.items()
                      if not (section == "output" and k in FREE_KEYS)}
            for section, keys in config.items()}
    stamp = {"config": _sha256(json.dumps(kept, sort_keys=True).encode()),
             "fmus": {Path(path).name: file_digest(path) for path in sorted(fmu_paths.values())}}
    record = config.get("excitation", {}).get("record_file")
    if record:          # a measured base motion: its samples, not only its file name
        stamp["config"] = _sha256((stamp["config"] + file_digest(record)).encode())
    return stamp


def load(out_dir, expected: dict) -> dict | None:
    """The checkpoint in ``out_dir`` (None if there is none), checked against ``expected``
    (a ``fingerprint``); a mismatch raises CheckpointError with a one-line reason."""
    path = Path(out_dir) / SPOOL / CHECKPOINT
    if not path.exists():
        return None
    try:
        saved = json.loads(path.read_text())
    except ValueError as error:
        raise CheckpointError(f"checkpoint {path} is not readable ({error})") from None
    written = saved.get("format") if isinstance(saved, dict) else None
    if written != FORMAT:
        raise CheckpointError(f"checkpoint {path} was written by another version of piezofmu "
                              f"(format {written!r}, this one {FORMAT!r}); run without "
                              f"--resume to start again")
    found = saved["fingerprint"]
    if found["config"] != expected["config"]:
        raise CheckpointError(f"checkpoint {path} was made with another config (sha256 "
                              f"{found['config'][:12]}, this config {expected['config'][:12]});"
                              f" run without --resume to start again")
    for name, digest in expected["fmus"].items():
        if found["fmus"].get(name) != digest:
            raise CheckpointError(f"checkpoint {path} was made with another build of "
                                  f"{name}; run without --resume to start again")
    return saved


def mark_complete(out_dir):
    """Mark the last checkpoint as that of a run whose results are all written."""
    path = Path(out_dir) / SPOOL / CHECKPOINT
    saved = json.loads(path.read_text())
    saved["complete"] = True
    _write_atomically(path, saved)


def _write_atomically(path: Path, data: dict):
    scratch = path.with_suffix(".tmp")
    with open(scratch, "w") as handle:
        json.dump(data, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(scratch, path)


def discard(out_dir):
    """Remove the checkpoint of an earlier run in ``out_dir`` (a new run starts)."""
    (Path(out_dir) / SPOOL / CHECKPOINT).unlink(missing_ok=True)


def load_counts(out_dir) -> dict:
    """The spool's record counts saved in the checkpoint of ``out_dir``."""
    return json.loads((Path(out_dir) / SPOOL / CHECKPOINT).read_text())["store"]["counts"]


def restore_fmus(instances: dict, saved: dict):
    """Deserialize every FMU's saved state into the fresh ``instances`` (name -> instance)."""
    for name, instance in instances.items():
        fmu = saved["fmus"][name]
        state = instance.deserialize(base64.b64decode(fmu["state"]), fmu["time"])
        instance.set_state(state)
        instance.free_state(state)


class Checkpointer:
    """Called after every step (``on_step``): saves a checkpoint when one is due.

    ``every_sim_s``/``every_wall_s``: simulated/wall seconds between checkpoints (0: never
    by that measure). ``extra()``: JSON-safe state of the caller, saved along.
    """

    def __init__(self, out_dir, stamp: dict, master, instances: dict, store,
                 every_sim_s: float = 0.0, every_wall_s: float = 0.0, extra=dict):
        self.path = Path(out_dir) / SPOOL / CHECKPOINT
        self.stamp, self.master, self.instances, self.store = stamp, master, instances, store
        self.every_sim, self.every_wall, self.extra = every_sim_s, every_wall_s, extra
        self.last_sim, self.last_wall = master.time, wallclock.monotonic()
        self.saved = 0

    def __call__(self, time: float):
        if (self.every_sim and time - self.last_sim >= self.every_sim * (1 - 1e-12)) or \
                (self.every_wall and wallclock.monotonic() - self.last_wall >= self.every_wall):
            self.save()

    def save(self):
        fmus = {}
        for name, instance in self.instances.items():
            state = instance.get_state()
            try:
                fmus[name] = {"time": instance.time,
                              "state": base64.b64encode(instance.serialize(state)).decode()}
            finally:
                instance.free_state(state)
        checkpoint = {"format": FORMAT, "fingerprint": self.stamp, "time": self.master.time,
                      "complete": False, "master": self.master.get_state(), "fmus": fmus,
                      "store": self.store.state(), "extra": self.extra()}
        _write_atomically(self.path, checkpoint)
        self.last_sim, self.last_wall = self.master.time, wallclock.monotonic()
        self.saved += 1
