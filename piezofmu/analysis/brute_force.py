"""Brute-force bifurcation diagram: sweep the excitation frequency up and down, let the
transient die at each frequency, record every impact (the picture continuation is compared
with), classify the motion and estimate its rotation number.

Each sweep is warm-started: the state at the end of one frequency (an integer number of
periods, so the base phase is 0 again) starts the next, which shows hysteresis between the
up and the down sweep. The sweeps run in parallel on local processes; with more workers
than sweeps each sweep is cut into segments, each starting from the config's initial state
and given extra transient periods.

Motion classification over the recorded impacts (the impact map x_k -> x_{k+1}): ``P-n``
when the stroboscopic samples (the state every period) repeat with period n
(``stroboscopic_period``); otherwise ``quasi-periodic`` when the samples lie on a closed curve around
their centroid, turning by a consistent angle (the rotation number rho, turns per period),
else ``irregular``. After a Neimark-Sacker point the P-1 orbit loses stability through a
complex pair exp(+-i 2 pi rho0): the invariant circle born there turns by rho ~ rho0.
"""
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import math

import numpy as np

from .system import CoupledSystem
from .trajectory import EventSimulation

PERIODIC_TOL = 1e-4     #: relative: stroboscopic samples this close count as one point
LOCK_TOL = 1e-3        #: P-n: samples n apart this close, relative to the samples' spread
MAX_PERIOD = 16


@dataclass
class SweepPoint:
    """What one frequency of a sweep settled on."""

    frequency: float
    direction: str                  #: "up" or "down"
    impact_velocities: list = field(default_factory=list)   #: driving tip, before (m/s)
    impact_phases: list = field(default_factory=list)       #: t / T mod 1
    velocities_after: list = field(default_factory=list)    #: driving tip, after (m/s)
    average_power: float = 0.0      #: W, over the recorded periods
    impacts_per_period: float = 0.0
    motion: str = ""                #: P-n, quasi-periodic, irregular, no impacts, ...
    rotation_number: float = float("nan")   #: turns per period (quasi-periodic motion)


def stroboscopic_period(samples: np.ndarray, tol: float = PERIODIC_TOL, scale=None) -> int:
    """Smallest n <= MAX_PERIOD with samples[k + n] = samples[k], else 0.

    P-1: the samples' spread is below ``tol`` of ``scale`` (per component; default: the
    samples' largest magnitude). P-n: samples n apart differ by less than ``LOCK_TOL`` of
    the spread (so that a small invariant circle whose rotation number is near k/n is not
    taken for a P-n orbit)."""
    largest = np.max(np.abs(samples), axis=0)
    scale = np.maximum(largest if scale is None else np.maximum(scale, largest), 1e-300)
    spread = np.max(np.abs(samples - samples.mean(axis=0)), axis=0)
    if np.all(spread < tol * scale):
        return 1
    floor = spread + tol * scale
    for n in range(2, min(MAX_PERIOD, len(samples) // 3) + 1):
        if np.all(np.max(np.abs(samples[n:] - samples[:-n]), axis=0) < LOCK_TOL * floor):
            return n
    return 0


def rotation_number(samples: np.ndarray, centre: np.ndarray | None = None) -> float:
    """Mean turn per step of the samples around ``centre`` (default: their centroid), in
    the plane of their two principal directions, in [0, 1/2] (the sense of turning depends
    on the projection, as exp(+-i 2 pi rho) are one pair); NaN unless every step turns the
    same way (the samples then lie on a closed curve around the centre)."""
    x = np.asarray(samples, dtype=float)
    scale = np.maximum(np.std(x, axis=0), 1e-300)
    x = x / scale
    c = x.mean(axis=0) if centre is None else np.asarray(centre) / scale
    u, _, vt = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)
    plane = (x - c) @ vt[:2].T
    angle = np.unwrap(np.arctan2(plane[:, 1], plane[:, 0]))
    steps = np.diff(angle)
    if len(steps) < 3 or not (np.all(steps > 0) or np.all(steps < 0)):
        return float("nan")
    turn = ((angle[-1] - angle[0]) / (2 * math.pi * len(steps))) % 1.0
    return float(min(turn, 1.0 - turn))


def classify(samples: np.ndarray, scale=None) -> tuple:
    """(motion, rotation number) from the stroboscopic samples (``scale``: the size of each
    state component along the motion, see ``stroboscopic_period``)."""
    n = stroboscopic_period(samples, scale=scale)
    if n:
        return f"P-{n}", float("nan")
    rho = rotation_number(samples)
    return ("quasi-periodic", rho) if math.isfinite(rho) else ("irregular", float("nan"))


def _record(system, y, transient: int, record: int, centre=None) -> tuple:
    """Run ``transient`` then ``record`` periods from y at t = 0: (SweepPoint, y_end).
    The rotation number is taken about ``centre`` (a state x, default the centroid)."""
    sim = EventSimulation(system)
    run = sim.run(y, 0.0, transient * system.period)
    y, t, state = run.y_end, run.t_end, run.state
    samples, impacts, energy = [y[:5].copy()], [], 0.0
    for k in range(record):
        step = sim.run(y, t, (transient + k + 1) * system.period, state=state)
        impacts += step.impacts
        energy += step.energy
        y, t, state = step.y_end, step.t_end, step.state
        samples.append(y[:5].copy())
    point = SweepPoint(system.frequency, "", [i["vd_before"] for i in impacts],
                       [(i["t"] / system.period) % 1.0 for i in impacts],
                       [i["vd_after"] for i in impacts],
                       energy / (record * system.period), len(impacts) / record)
    if not impacts:
        point.motion = "no impacts"
    else:
        samples = np.array(samples)
        # a component small at the stroboscopic phase (the bimorph at rest at t = 0 mod T)
        # is measured against its size at the impacts, not against itself
        along = np.max(np.abs([i["y_before"][:5] for i in impacts]), axis=0)
        point.motion, point.rotation_number = classify(samples, along)
        if point.motion == "quasi-periodic" and centre is not None:
            point.rotation_number = rotation_number(samples, centre)
    return point, y


def settle(config, frequency: float, y0, transient: int, record: int) -> tuple:
    """Run ``transient`` then ``record`` periods from y0 (base phase 0): (SweepPoint, y_end)."""
    system = CoupledSystem(config, frequency)
    return _record(system, system.augment(y0, 0.0), transient, record)


def invariant_circle(orbit, perturbation: float = 1e-4, transient: int = 600,
                     record: int = 300) -> SweepPoint:
    """The motion that an unstable P-n orbit just past a Neimark-Sacker point leaves for:
    the event-driven run from the orbit's state at t = 0 (mod nT), every state component
    scaled by (1 + ``perturbation``). Past a supercritical NS it settles on the invariant
    circle around the orbit: ``motion`` quasi-periodic (or P-k where it locks), the
    rotation number about the orbit's state close to arg(lambda) / 2 pi at the NS."""
    if orbit.n != 1:
        raise ValueError(f"invariant_circle needs a P-1 orbit (the stroboscopic map), got P-{orbit.n}")
    y0 = orbit.state_at(0.0)
    y = np.array(y0, dtype=float)
    y[:5] *= 1.0 + perturbation
    point, _ = _record(orbit.system, y, transient, record, centre=y0[:5])
    point.direction = "from NS"
    return point


def circles_after_ns(branches, count: int = 4, **options) -> list:
    """``invariant_circle`` at the first ``count`` points past every located NS point of
    ``branches`` (P-1 branches only), as SweepPoints (direction 'from NS')."""
    out = []
    for b in branches:
        if b.n != 1:
            continue
        for i, p in enumerate(b.points):
            if p.label != "NS":
                continue
            beyond = [q for q in b.points[i + 1:i + 1 + 3 * count]
                      if q.label == "" and q.orbit.stability == "unstable"][:count]
            out += [invariant_circle(q.orbit, **options) for q in beyond]
    return out


def _sweep(config, frequencies, direction, transient, record, first_transient):
    system = CoupledSystem(config, frequencies[0])
    ini = config["initial"]
    y = system.from_tips(0.0, ini["driving_z_m"], ini["driving_zdot_m_per_s"],
                         ini["piezo_z_m"], ini["piezo_zdot_m_per_s"], ini["voltage_v"])
    out = []
    for k, f in enumerate(frequencies):
        point, y = settle(config, f, y, first_transient if k == 0 else transient, record)
        point.direction = direction
        out.append(point)
    return out


def check_options(points: int, transient: int, record: int):
    """ValueError naming the option unless points >= 2, transient >= 1, record >= 4."""
    if points < 2:
        raise ValueError(f"points must be >= 2, got {points}")
    if transient < 1 or record < 4:
        raise ValueError(f"transient must be >= 1 and record >= 4 periods, got {transient}, "
                         f"{record}")


def brute_force(config, f_from: float, f_to: float, points: int, transient: int = 100,
                record: int = 60, workers: int = 2, directions=("up", "down")) -> list:
    """SweepPoints of the up and down sweeps over [f_from, f_to] (``points`` frequencies),
    run in ``workers`` local processes (1: in this process)."""
    check_options(points, transient, record)
    grid = np.linspace(min(f_from, f_to), max(f_from, f_to), points)
    segments = max(1, workers // len(directions))
    jobs = []
    for direction in directions:
        freqs = grid if direction == "up" else grid[::-1]
        for part in np.array_split(freqs, min(segments, points)):
            jobs.append((config, [float(f) for f in part], direction, transient, record,
                         3 * transient))
    if workers <= 1:
        results = [_sweep(*job) for job in jobs]
    else:
        from ..run.signals import stop_workers, worker_signals
        # a stop (Ctrl-C, SIGTERM) is the parent's: it ends the workers, not waits for them
        pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_signals)
        try:
            results = list(pool.map(_sweep, *zip(*jobs)))
        except BaseException:
            stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    return [p for part in results for p in part]


def write_csv(points, path):
    """brute_force.csv: one row per impact recorded (frequency, sweep, velocity, phase) and
    the frequency's motion, rotation number, average power."""
    import csv
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["frequency_hz", "sweep", "motion", "rotation_number",
                         "average_power_w", "impacts_per_period", "impact_velocity_m_per_s",
                         "velocity_after_m_per_s", "impact_phase"])
        for p in points:
            triples = list(zip(p.impact_velocities, p.velocities_after, p.impact_phases)) \
                or [("", "", "")]
            for v, va, phase in triples:
                writer.writerow([p.frequency, p.direction, p.motion, p.rotation_number,
                                 p.average_power, p.impacts_per_period, v, va, phase])
    return path


def summary(points) -> list:
    """Text lines: runs of equal motion along each sweep (and past NS points)."""
    lines = []
    for direction in ("up", "down", "from NS"):
        run = [p for p in points if p.direction == direction]
        start = 0
        for k in range(1, len(run) + 1):
            if k == len(run) or run[k].motion != run[start].motion:
                a, b = run[start], run[k - 1]
                rho = [p.rotation_number for p in run[start:k]
                       if math.isfinite(p.rotation_number)]
                extra = f", rotation number {min(rho):.4f}-{max(rho):.4f}" if rho else ""
                lines.append(f"{'sweep ' if direction != 'from NS' else ''}{direction}: "
                             f"{a.frequency:.6g}-{b.frequency:.6g} Hz "
                             f"{a.motion}{extra}")
                start = k
    return lines
