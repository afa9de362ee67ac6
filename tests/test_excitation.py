"""The base motions of BaseExcitation (piezofmu.physics.excitation) and the FMU itself:
known record -> known displacement, chirp frequency law, random PSD, bad parameters."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.signal import welch

from piezofmu.cosim.instance import FmuError
from piezofmu.physics import excitation as ex

A, F = 2e-3, 7.96
W = 2 * math.pi * F


def _sine_record(cycles, dt, offset=0.0):
    t = np.arange(0.0, cycles / F + dt / 2, dt)
    return t, -A * W * W * np.sin(W * t) + offset


@pytest.mark.parametrize("cycles", [80, 80.4])
def test_record_integrates_to_its_known_displacement(cycles):
    """A sine acceleration record with a sensor offset: the drift-free integration returns
    the sine's displacement, whole number of cycles or not (Hann leakage ~ 1/n^3)."""
    dt = 1e-4
    motion = ex.RecordMotion(*_sine_record(cycles, dt, offset=0.3))
    ts = np.linspace(0.0, motion.end, 2001)
    got = np.array([motion.at(t) for t in ts])
    # linear interpolation of the samples: |a''| dt^2 / 8 relative to a, (W dt)^2 / 8 ~ 3e-6
    assert np.max(np.abs(got[:, 0] - A * np.sin(W * ts))) < 2e-5 * A
    assert np.max(np.abs(got[:, 1] - A * W * np.cos(W * ts))) < 2e-5 * A * W
    assert np.max(np.abs(got[:, 2] + A * W * W * np.sin(W * ts))) < 2e-5 * A * W * W


def test_record_outputs_are_consistent():
    """z, zdot, a are exact integrals of each other: a is the right slope of zdot, etc."""
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 300))
    motion = ex.RecordMotion(t, rng.normal(0.0, 1.0, t.size))
    h = 1e-7
    for s in rng.uniform(t[0], t[-1] - 2e-3, 20):
        z0, v0, a0, j0 = motion.at(s)
        z1, v1, a1, _ = motion.at(s + h)
        if motion.next_breakpoint(s) > s + h:
            assert (v1 - v0) / h == pytest.approx(a0 + j0 * h / 2, rel=1e-6, abs=1e-9)
            assert (z1 - z0) / h == pytest.approx(v0 + a0 * h / 2, rel=1e-6, abs=1e-12)
            assert a1 == pytest.approx(a0 + j0 * h, rel=1e-12)


@pytest.mark.parametrize("sweep", ["linear", "log"])
def test_chirp_crosses_zero_where_its_phase_says(sweep):
    """z = Q sin(phi): zeros of z at phi = k pi with the documented phase law."""
    f0, f1, T = 2.0, 20.0, 5.0
    chirp = ex.ChirpMotion(f0, f1, T, sweep, amplitude=A)
    if sweep == "linear":
        phase = lambda t: 2 * math.pi * (f0 * t + (f1 - f0) * t * t / (2 * T))  # noqa: E731
        freq = lambda t: f0 + (f1 - f0) * t / T  # noqa: E731
    else:
        k = f1 / f0
        phase = lambda t: 2 * math.pi * f0 * T * (k ** (t / T) - 1) / math.log(k)  # noqa: E731
        freq = lambda t: f0 * k ** (t / T)  # noqa: E731
    for n in (3, 17, 40, 71):
        crossing = brentq(lambda t: phase(t) - n * math.pi, 0.0, T)
        lo, hi = crossing - 0.2 / freq(crossing) / 2, crossing + 0.2 / freq(crossing) / 2
        found = brentq(lambda t: chirp.at(t)[0], lo, hi, xtol=1e-14)
        assert found == pytest.approx(crossing, abs=1e-11)
        assert chirp.frequency(crossing) == pytest.approx(freq(crossing), rel=1e-12)
    # after the sweep the frequency is held at f1
    assert chirp.frequency(T + 1.0) == f1


@pytest.mark.parametrize("sweep", ["linear", "log"])
def test_chirp_constant_acceleration_is_consistent(sweep):
    """Constant acceleration amplitude: a is z'' (central differences), and its amplitude
    is B to second order in the documented quadrature term 3 f' / (2 pi f^2) (below 0.05
    here, so 0.13 %; the sampling of the peaks misses them by at most 0.05 %)."""
    B, T = 5.0, 20.0
    chirp = ex.ChirpMotion(2.0, 20.0, T, sweep, acceleration=B)
    h = 1e-5
    for t in (0.7, 4.1, 11.3, 19.9):
        zm, z0, zp = (chirp.at(t + d) for d in (-h, 0.0, h))
        assert (zp[0] - zm[0]) / (2 * h) == pytest.approx(z0[1], rel=1e-6)
        assert (zp[1] - zm[1]) / (2 * h) == pytest.approx(z0[2], rel=1e-6, abs=1e-6 * B)
        assert (zp[2] - zm[2]) / (2 * h) == pytest.approx(z0[3], rel=1e-5, abs=1e-4 * B)
    peaks = [abs(chirp.at(t)[2]) for t in np.linspace(1.0, T, 40001)]
    assert max(peaks) == pytest.approx(B, rel=2e-3)


def test_random_has_the_documented_psd():
    """Welch estimate of the samples: S in the band (within its statistical error), ~0
    outside."""
    psd, band, duration = 0.5, (5.0, 40.0), 200.0
    t, a = ex.random_record(psd, band, duration, seed=7)
    fs = 1.0 / (t[1] - t[0])
    assert fs == pytest.approx(ex.RANDOM_SAMPLES_PER_HZ * band[1])
    nperseg = 4096
    f, p = welch(a, fs=fs, nperseg=nperseg)
    inside = (f > band[0] + 1.0) & (f < band[1] - 1.0)
    segments = 2 * len(a) // nperseg - 1       # 50 % overlap
    # each Welch bin ~ S chi^2_{2K}/(2K); the mean over m bins has relative sd ~ 1/sqrt(K m)
    rel_sd = 1.0 / math.sqrt(segments * inside.sum() / 1.9)
    assert np.mean(p[inside]) == pytest.approx(psd, rel=4 * rel_sd)
    assert np.all(np.abs(p[inside] / psd - 1) < 0.5)
    outside = (f > band[1] + 5.0) | ((f < band[0] - 2.0) & (f > 0.0))
    assert np.max(p[outside]) < 1e-3 * psd
    assert np.var(a) == pytest.approx(psd * (band[1] - band[0]), rel=0.05)
    again = ex.random_record(psd, band, duration, seed=7)[1]
    assert np.array_equal(a, again)
    assert not np.array_equal(a, ex.random_record(psd, band, duration, seed=8)[1])


def test_fmu_outputs_and_output_derivatives(instantiate):
    fmu = instantiate("BaseExcitation", kind="chirp", start_hz=2.0, stop_hz=10.0,
                      duration=4.0, sweep="log", amplitude=A)
    motion = ex.ChirpMotion(2.0, 10.0, 4.0, "log", amplitude=A)
    for _ in range(3):
        fmu.step(0.37)
        z, zdot, a, rate = motion.at(fmu.time)
        assert fmu.get("z_base", "zdot_base", "a_base") == pytest.approx([z, zdot, a],
                                                                        rel=1e-13)
        assert fmu.get_derivative("a_base") == pytest.approx(rate, rel=1e-13)
        assert fmu.get_derivative("z_base") == pytest.approx(zdot, rel=1e-13)
        assert fmu.get("frequency_now") == pytest.approx(motion.frequency(fmu.time))


def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("case, message", [
    ("missing", "record_file '.*missing.csv' cannot be read"),
    ("time", "record_file: time must increase strictly, but sample 2"),
    ("nan", "record_file: acceleration sample 1 is not a finite number"),
    ("malformed", "record_file '.*': data row 2 is not two numbers"),
    ("column", "acceleration_column 'acc' is not a column"),
])
def test_bad_record_is_fmi2error(instantiate, tmp_path, case, message):
    files = {"time": "time,acceleration\n0,1\n0.1,2\n0.1,3\n",
             "nan": "time,acceleration\n0,1\n0.1,nan\n0.2,3\n",
             "malformed": "time,acceleration\n0,1\n0.1,x\n",
             "column": "time,acceleration\n0,1\n0.1,2\n"}
    path = str(tmp_path / "missing.csv") if case == "missing" else \
        _write(tmp_path / f"{case}.csv", files[case])
    extra = {"acceleration_column": "acc"} if case == "column" else {}
    with pytest.raises(FmuError, match=f"exitInitializationMode failed: .*{message}"):
        instantiate("BaseExcitation", kind="record", record_file=path, **extra)


@pytest.mark.parametrize("parameters, message", [
    ({"kind": "random", "psd": 1.0, "band_lo": 10.0, "band_hi": 10.0, "duration": 1.0},
     "band_lo and band_hi must satisfy 0 <= band_lo < band_hi"),
    ({"kind": "random", "psd": 0.0, "band_lo": 1.0, "band_hi": 10.0, "duration": 1.0},
     "psd must be"),
    ({"kind": "chirp", "start_hz": 0.0}, "start_hz must be"),
    ({"kind": "chirp", "sweep": "cubic", "amplitude": 1e-3}, "sweep must be one of linear, log"),
    ({"kind": "wave"}, "kind must be one of sine, chirp, record, random"),
    ({"kind": "random", "psd": 1.0, "band_lo": 1.0, "band_hi": 10.0, "seed": 1.5},
     "seed must be a whole number"),
])
def test_bad_parameter_is_fmi2error(instantiate, parameters, message):
    with pytest.raises(FmuError, match=message):
        instantiate("BaseExcitation", **parameters)


def test_record_shorter_than_the_run_is_fmi2error(instantiate, tmp_path):
    path = _write(tmp_path / "short.csv", "time,acceleration\n0,1\n0.1,2\n")
    fmu = instantiate("BaseExcitation", kind="record", record_file=path)
    fmu.step(0.1)
    with pytest.raises(FmuError, match=r"doStep failed: .*record_file covers \[0.0, 0.1\] s"):
        fmu.step(0.05)


def test_random_motion_shorter_than_the_run_is_fmi2error(instantiate):
    fmu = instantiate("BaseExcitation", kind="random", psd=1.0, band_lo=1.0, band_hi=10.0,
                      duration=0.2)
    fmu.step(0.2)
    with pytest.raises(FmuError, match=r"doStep failed: .*duration \(the random motion\) "
                                       r"covers \[0.0, 0.2"):
        fmu.step(0.01)
