"""Average harvested power of a periodic orbit, and of the directly excited bimorph.

Orbit: the harvested energy over each free-flight segment is the exact quadratic-form
integral int v^2 / R dt of ExactLTI (the 'energy_harvested' form of
``BeamSubsystem.quadratic_forms``, embedded in the combined state); impacts are
instantaneous and do not change v, so the average power is their sum over nT.

Directly excited bimorph: a copy of the piezo model with its clamp on the shaker
(``base_excited=True``), at the same frequency and amplitude; its steady state is the fixed
point of the one-period transition matrix Phi of the augmented 6x6 system
[x; F; s; c] (x = [q, q', v], F = 0): (I - Phi_xx) x0 = Phi_x,sc sc0 with sc0 = (0, Q) at
t = 0, and its power is the exact energy integral over that period divided by T.

Fair baseline: the same bimorph at the same base motion on its own optimal load R_opt
(closed form, ``physics.HarmonicLoad``), beside the configured load.
"""
import dataclasses

import numpy as np

from ..physics import BeamSubsystem, HarmonicLoad, SineBase


def average_power(orbit) -> float:
    """Mean of v^2 / R over the orbit's n excitation periods (W)."""
    s = orbit.system
    energy = sum(s.energy(y, dt) for y, dt in zip(orbit.after, orbit.intervals))
    return energy / orbit.duration


def orbit_voltage(orbit, samples: int = 2000):
    """(times, voltage) sampled along the orbit over nT from t_1."""
    s = orbit.system
    ts, vs = [], []
    per = max(8, samples // max(orbit.m, 1))
    for k, (y, dt) in enumerate(zip(orbit.after, orbit.intervals)):
        taus = np.linspace(0.0, dt, per, endpoint=False)
        ys = s.flow.sample(y, taus)
        ts.append(orbit.times[k] + taus)
        vs.append(ys[:, 4])
    return np.concatenate(ts), np.concatenate(vs)


def direct_bimorph(system, resistance: float | None = None) -> BeamSubsystem:
    """The bimorph of ``system`` with its base on the shaker (same Q and f), on its own
    load or on ``resistance`` (ohm)."""
    model = dataclasses.replace(system.piezo.model, base_excited=True)
    if resistance is not None:
        model = dataclasses.replace(
            model, electrical=dataclasses.replace(model.electrical, resistance=resistance))
    return BeamSubsystem(model, SineBase(system.amplitude, system.frequency))


def optimal_load(system) -> float:
    """R_opt (ohm) of the directly excited bimorph of ``system`` (closed form)."""
    return HarmonicLoad(direct_bimorph(system).model, system.omega,
                        system.amplitude).optimal_resistance


def direct_steady_state(system, resistance: float | None = None):
    """(y0 at t = 0 over [q, q', v, F, s, c], average power (W), voltage amplitude (V)) of
    the directly excited bimorph on its own load or on ``resistance`` (ohm)."""
    sub = direct_bimorph(system, resistance)
    period = system.period
    phi = sub.lti.transition(period)
    x, sc = slice(0, 3), slice(4, 6)
    sc0 = np.array([0.0, system.amplitude])
    x0 = np.linalg.solve(np.eye(3) - phi[x, x], phi[x, sc] @ sc0)
    y0 = np.concatenate([x0, [0.0], sc0])
    _, integrals = sub.lti.step(y0, period)
    # the steady voltage is a sinusoid at Omega: amplitude from v(0) and v'(0)
    v0, dv0 = y0[2], (sub.state_matrix() @ y0)[2]
    amplitude = float(np.hypot(v0, dv0 / system.omega))
    return y0, integrals["energy_harvested"] / period, amplitude


def direct_power(system, resistance: float | None = None) -> float:
    """Average power (W) of the directly excited bimorph at the system's frequency."""
    return direct_steady_state(system, resistance)[1]
