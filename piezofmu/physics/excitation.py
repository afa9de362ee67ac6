"""Base motions for the BaseExcitation FMU: sine, chirp, a measured record, random.

Every motion gives, at any time t (s), the base displacement z (m), velocity zdot (m/s),
acceleration a (m/s^2) and the acceleration's rate a' (m/s^3), mutually consistent: z is the
exact double integral of a. ``next_breakpoint(t)`` is the first time after t where a' jumps
(the samples of a record); a host that passes a on as a first-order hold a(t) + a'(t) tau
and ends its steps there reproduces piecewise-linear motions exactly.

Kinds:
  * ``SineMotion``: z = Q sin(2 pi f t), the internal sine of the beam FMUs.
  * ``ChirpMotion``: z = E(t) sin(phi(t)) with instantaneous frequency f(t) = phi'/(2 pi)
    swept from f0 to f1 over [0, T], then held at f1: linear, f = f0 + (f1 - f0) t / T,
    phi = 2 pi (f0 t + (f1 - f0) t^2 / (2 T)); or logarithmic, f = f0 k^(t/T), k = f1/f0,
    phi = 2 pi f0 T (k^(t/T) - 1) / ln k. Constant displacement amplitude: E = Q. Constant
    acceleration amplitude B: E = -B / (2 pi f(t))^2, so that a = B sin(phi) plus a term
    in quadrature, 3 f' / (2 pi f^2) B cos(phi) for a linear sweep, and smaller ones (that
    ratio is 0.4 % at 10 Hz for 2 to 20 Hz in 20 s): the amplitude is B to second order in
    it. a stays the exact second derivative of z.
  * ``RecordMotion``: acceleration samples (t_i, a_i), linear between them, integrated
    exactly to velocity and displacement. Drift (``drift_free``): the record leaves a
    sensor offset, the initial velocity and the initial displacement open; they are the
    ones that minimise the Hann-weighted mean square displacement over the record (a
    vibration about a fixed point). The corrected acceleration (record minus the offset)
    is what the FMU outputs, so a, zdot and z stay consistent. On a sine of n cycles the
    error is what a Hann window leaks, of relative order 1/n^3 (measured: 1.1e-2 of the
    amplitude for 9.55 cycles, 2.5e-3 for 10, 2.4e-4 for 24, below 1e-5 for 80), plus the
    linear interpolation of the samples; drift from an offset that varies in time is not
    removed.
  * ``random_record``: band-limited Gaussian acceleration with one-sided PSD S
    ((m/s^2)^2/Hz) in [f_lo, f_hi] and zero outside, sampled at 20 f_hi over the duration:
    white Gaussian samples of variance S fs / 2 (a one-sided PSD of S), band-passed by
    zeroing their FFT outside the band, seeded (numpy default_rng), then a RecordMotion.
    The samples have the PSD S in the band; linear interpolation between them lowers it by
    sinc^2(f / fs), at most 0.8 % at f_hi.
"""
import csv
import math
from pathlib import Path

import numpy as np

from . import checks
from .base_motion import SineBase, cubic

KINDS = ("sine", "chirp", "record", "random")
SWEEPS = ("linear", "log")
RANDOM_SAMPLES_PER_HZ = 20.0    # sample rate of a random record, times its top frequency


class SineMotion(SineBase):
    """z = Q sin(2 pi f t): amplitude Q (m), frequency f (Hz) (``base_motion.SineBase``)."""

    _NAMES = ("amplitude", "frequency")


class ChirpMotion:
    """Swept sine (see the module docstring). Frequencies in Hz, duration in s.

    Exactly one of ``amplitude`` (m, constant displacement) and ``acceleration`` (m/s^2,
    constant acceleration amplitude) is given.
    """

    def __init__(self, start_hz: float, stop_hz: float, duration: float, sweep: str = "linear",
                 amplitude: float | None = None, acceleration: float | None = None):
        self.f0 = checks.positive("start_hz", start_hz)
        self.f1 = checks.positive("stop_hz", stop_hz)
        self.duration = checks.positive("duration", duration)
        if sweep not in SWEEPS:
            raise ValueError(f"sweep must be one of {', '.join(SWEEPS)}, got {sweep!r}")
        if sweep == "log" and self.f0 == self.f1:
            sweep = "linear"     # the same motion; log's rate ln(f1/f0) would vanish
        self.sweep = sweep
        if (amplitude is None) == (acceleration is None):
            raise ValueError("give exactly one of amplitude (m) and acceleration (m/s^2)")
        self.amplitude = None if amplitude is None else checks.non_negative("amplitude",
                                                                            amplitude)
        self.acceleration = None if acceleration is None else checks.non_negative(
            "acceleration", acceleration)
        self.rate = (math.log(self.f1 / self.f0) / self.duration if sweep == "log"
                     else (self.f1 - self.f0) / self.duration)

    def _frequency_derivatives(self, t: float) -> tuple[float, float, float]:
        """(f, f', f'') at t in [0, T], then f1 held."""
        if t >= self.duration:
            return self.f1, 0.0, 0.0
        if self.sweep == "log":
            f = self.f0 * math.exp(self.rate * t)
            return f, self.rate * f, self.rate**2 * f
        return self.f0 + self.rate * t, self.rate, 0.0

    def frequency(self, t: float) -> float:
        """Instantaneous frequency f(t) = phi'(t) / (2 pi) (Hz)."""
        return self._frequency_derivatives(max(t, 0.0))[0]

    def phase(self, t: float) -> float:
        """phi(t) (rad), continuous; after the sweep it grows at 2 pi f1."""
        tau = min(max(t, 0.0), self.duration)
        if self.sweep == "log":
            phi = 2.0 * math.pi * self.f0 * math.expm1(self.rate * tau) / self.rate
        else:
            phi = 2.0 * math.pi * (self.f0 * tau + 0.5 * self.rate * tau * tau)
        return phi + 2.0 * math.pi * self.f1 * max(t - self.duration, 0.0)

    def _envelope(self, f: float, df: float, ddf: float, t: float):
        """(E, E', E'', E''') of the amplitude envelope."""
        if self.amplitude is not None:
            return self.amplitude, 0.0, 0.0, 0.0
        e = -self.acceleration / (2.0 * math.pi * f) ** 2
        if t >= self.duration:
            return e, 0.0, 0.0, 0.0
        if self.sweep == "log":           # f^-2 = f0^-2 exp(-2 lambda t)
            k = -2.0 * self.rate
            return e, k * e, k * k * e, k**3 * e
        r = df / f                         # f linear: (f^-2)^(n) = (-1)^n (n+1)! r^n f^-2
        return e, -2.0 * r * e, 6.0 * r * r * e, -24.0 * r**3 * e

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(z, zdot, a, a') at t: derivatives of E sin(phi) by the Leibniz rule."""
        f, df, ddf = self._frequency_derivatives(max(t, 0.0))
        p1, p2, p3 = 2 * math.pi * f, 2 * math.pi * df, 2 * math.pi * ddf
        phi = self.phase(t)
        s, c = math.sin(phi), math.cos(phi)
        sin_d = (s, p1 * c, p2 * c - p1 * p1 * s, (p3 - p1**3) * c - 3.0 * p1 * p2 * s)
        e = self._envelope(f, df, ddf, max(t, 0.0))
        binomial = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1))
        return tuple(sum(b * e[n - k] * sin_d[k] for k, b in enumerate(binomial[n]))
                     for n in range(4))

    def next_breakpoint(self, t: float) -> float:
        return self.duration if t < self.duration else math.inf


class RecordMotion:
    """Acceleration samples a_i (m/s^2) at strictly increasing times t_i (s), linear between
    them, integrated without drift (module docstring). Defined on [t_0, t_last]."""

    def __init__(self, times, accelerations, source: str = "record_file"):
        self.source = source       # what the samples come from, for messages
        t = np.asarray(times, dtype=float)
        a = np.asarray(accelerations, dtype=float)
        check_samples(t, a)
        self.t, self.a_raw = t, a
        self.a, v0, z0 = drift_free(t, a)
        self.v, self.z = _integrals(t, self.a, v0, z0)
        self.slopes = np.diff(self.a) / np.diff(t)
        # a time this close to a sample counts as that sample (a host's clock that sums
        # step lengths misses it by rounding; the wrong slope over a step would not)
        self.tolerance = 1e-7 * float(np.min(np.diff(t)))

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def _segment(self, t: float) -> int:
        """Index i of the interval [t_i, t_i+1) holding t (the last one at the end), t
        within ``tolerance`` of a sample counting as that sample."""
        return int(min(max(np.searchsorted(self.t, t + self.tolerance, side="right") - 1, 0),
                       len(self.t) - 2))

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(z, zdot, a, a') at t; a' is the slope of the interval t starts (right limit)."""
        if not self.start <= t <= self.end * (1 + 1e-12) + 1e-12:
            raise ValueError(f"{self.source} covers [{self.start!r}, {self.end!r}] s, "
                             f"asked for t = {t!r} s")
        i = self._segment(t)
        j = self.slopes[i]
        z, zdot, a = cubic(self.z[i], self.v[i], self.a[i], j, t - self.t[i])
        return float(z), float(zdot), float(a), float(j)

    def next_breakpoint(self, t: float) -> float:
        k = int(np.searchsorted(self.t, t + self.tolerance, side="right"))
        return float(self.t[k]) if k < len(self.t) else math.inf


def _integrals(t: np.ndarray, a: np.ndarray, v0: float = 0.0, z0: float = 0.0):
    """(v, z) at the samples: exact integrals of the piecewise-linear a from v0, z0."""
    dt, da = np.diff(t), np.diff(a)
    v = v0 + np.concatenate(([0.0], np.cumsum(dt * (a[:-1] + 0.5 * da))))
    z = z0 + np.concatenate(([0.0], np.cumsum(dt * (v[:-1] + dt * (a[:-1] / 2 + da / 6)))))
    return v, z


def drift_free(t: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(corrected a, v0, z0) of a record (see the module docstring).

    An acceleration record leaves three constants open: a sensor offset b, the initial
    velocity v0 and displacement z0; the displacement is z(t) = Z(t) + z0 + v0 tau - b
    tau^2 / 2 (tau = t - t0, Z the double integral from rest). They are chosen to minimise
    the Hann-weighted mean square displacement, int w(t) z(t)^2 dt with w = sin^2(pi tau /
    T): a weighted least-squares fit of the quadratic -(z0 + v0 tau - b tau^2 / 2) to Z. The
    weight vanishes smoothly at both ends, so the true displacement of an oscillation
    leaks into the fit only as much as a Hann window leaks at its frequency, which falls
    as the cube of the number of cycles in the record, whole or not.
    """
    span = t[-1] - t[0]
    tau = (t - t[0]) / span
    _, big_z = _integrals(t, a)
    weight = np.sqrt(np.sin(np.pi * tau) ** 2 * np.gradient(t))
    basis = np.stack([np.ones_like(tau), tau, tau * tau], axis=1)
    coef, *_ = np.linalg.lstsq(basis * weight[:, None], -big_z * weight, rcond=None)
    z0, v0, half_b = coef[0], coef[1] / span, coef[2] / span**2
    return a + 2.0 * half_b, float(v0), float(z0)


def check_samples(t: np.ndarray, a: np.ndarray, name: str = "record_file"):
    """Raise ValueError naming ``name`` unless t, a are finite, of one length >= 2, and t
    strictly increasing."""
    if t.ndim != 1 or t.shape != a.shape or len(t) < 2:
        raise ValueError(f"{name} must hold at least two samples of time and acceleration")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: time sample {int(np.argmin(np.isfinite(t)))} is not a "
                         "finite number")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: acceleration sample {int(np.argmin(np.isfinite(a)))} is "
                         "not a finite number")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0))
        raise ValueError(f"{name}: time must increase strictly, but sample {i + 1} "
                         f"(t = {t[i + 1]!r} s) does not follow sample {i} (t = {t[i]!r} s)")


def _column(header: list, column: str, name: str) -> int:
    if column in header:
        return header.index(column)
    if column.isdigit() and int(column) < len(header):
        return int(column)
    raise ValueError(f"{name} {column!r} is not a column of the record (columns: "
                     f"{', '.join(header)})")


def load_record(path, time_column: str = "time", acceleration_column: str = "acceleration",
                scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(t (s), a (m/s^2)) from a CSV with a header row; a is multiplied by ``scale``.

    Columns are named by their header or by their 0-based index (a digit string). Lines
    starting with '#' are comments (a record's provenance goes there).
    """
    checks.finite("scale", scale)
    path = Path(path)
    try:
        with open(path, newline="") as handle:
            rows = [r for r in csv.reader(line for line in handle
                                          if line.strip() and not line.lstrip().startswith("#"))]
    except OSError as error:
        raise ValueError(f"record_file {str(path)!r} cannot be read: {error.strerror}") from None
    if not rows:
        raise ValueError(f"record_file {str(path)!r} is empty")
    header = [h.strip() for h in rows[0]]
    ti = _column(header, str(time_column), "time_column")
    ai = _column(header, str(acceleration_column), "acceleration_column")
    t, a = [], []
    for number, row in enumerate(rows[1:], start=2):
        try:
            t.append(float(row[ti]))
            a.append(float(row[ai]))
        except (ValueError, IndexError):
            raise ValueError(f"record_file {str(path)!r}: data row {number - 1} is not two "
                             f"numbers in columns {ti} and {ai}: {','.join(row)!r}") from None
    t, a = np.array(t), np.array(a) * scale
    check_samples(t, a)
    return t, a


def random_record(psd: float, band: tuple[float, float], duration: float,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(t, a) samples of band-limited Gaussian acceleration (module docstring)."""
    psd = checks.positive("psd", psd)
    lo, hi = float(band[0]), float(band[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ValueError("band_lo and band_hi must satisfy 0 <= band_lo < band_hi (Hz), got "
                         f"[{lo!r}, {hi!r}]")
    duration = checks.positive("duration", duration)
    fs = RANDOM_SAMPLES_PER_HZ * hi
    n = int(math.ceil(duration * fs)) + 1
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    if not np.any((freqs >= lo) & (freqs <= hi) & (freqs > 0.0)):
        raise ValueError(f"band_lo, band_hi: [{lo!r}, {hi!r}] Hz holds no frequency resolved over "
                         f"{duration!r} s (resolution {fs / n!r} Hz)")
    white = np.random.default_rng(int(seed)).normal(0.0, math.sqrt(psd * fs / 2.0), n)
    spectrum = np.fft.rfft(white)
    spectrum[(freqs < lo) | (freqs > hi) | (freqs == 0.0)] = 0.0
    return np.arange(n) / fs, np.fft.irfft(spectrum, n)


def motion_from(kind: str, **p):
    """A motion of ``kind`` from its parameters (names as in the BaseExcitation FMU)."""
    if kind == "sine":
        return SineMotion(p["amplitude"], p["frequency"])
    if kind == "chirp":
        constant = p.get("constant", "displacement")
        if constant not in ("displacement", "acceleration"):
            raise ValueError("constant must be one of displacement, acceleration, "
                             f"got {constant!r}")
        return ChirpMotion(p["start_hz"], p["stop_hz"], p["duration"], p["sweep"],
                           **({"amplitude": p["amplitude"]} if constant == "displacement"
                              else {"acceleration": p["acceleration"]}))
    if kind == "record":
        return RecordMotion(*load_record(p["record_file"], p["time_column"],
                                         p["acceleration_column"], p["scale"]))
    if kind == "random":
        return RecordMotion(*random_record(p["psd"], (p["band_lo"], p["band_hi"]),
                                           p["duration"], p["seed"]),
                            source="duration (the random motion)")
    raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
