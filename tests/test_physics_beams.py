"""Physics of the two beam FMUs against closed forms written out here.

Every expected value in this file comes from a formula in the test (damped oscillator,
frequency response functions, Simpson integrals, hand arithmetic of docs/design.md's lumped
formulas), never from piezofmu code. The FMUs are driven through fmpy (FmuInstance).
"""
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq, minimize_scalar

from piezofmu.physics import BimorphGeometry, euler_bernoulli, piezo_bimorph

RAYLEIGH = 33.0 / 140.0

# --- independent reference values -----------------------------------------------------


def _beta1() -> float:
    """First root of 1 + cos b cosh b = 0, by bisection-safe brentq then Newton polish."""
    f = lambda b: 1.0 + math.cos(b) * math.cosh(b)           # noqa: E731
    df = lambda b: -math.sin(b) * math.cosh(b) + math.cos(b) * math.sinh(b)  # noqa: E731
    b = brentq(f, 1.7, 2.0, xtol=1e-15)
    for _ in range(3):
        b -= f(b) / df(b)
    return b


BETA1 = _beta1()
LAMBDA1 = (math.sinh(BETA1) - math.sin(BETA1)) / (math.cosh(BETA1) + math.cos(BETA1))


def eb_shape(xi):
    """Unnormalised first clamped-free mode at xi = x/L (written out again here)."""
    b = BETA1 * xi
    return math.cosh(b) - math.cos(b) - LAMBDA1 * (math.sinh(b) - math.sin(b))


def eb_shape_slope(xi):
    b = BETA1 * xi
    return BETA1 * (math.sinh(b) + math.sin(b) - LAMBDA1 * (math.cosh(b) - math.cos(b)))


def damped_free(t, z0, v0, wn, zeta):
    """x(t) = e^{-zeta wn t}(A cos wd t + B sin wd t) and its derivative."""
    t = np.asarray(t, dtype=float)
    s = zeta * wn
    wd = wn * math.sqrt(1.0 - zeta**2)
    a, b = z0, (v0 + s * z0) / wd
    e = np.exp(-s * t)
    c, sn = np.cos(wd * t), np.sin(wd * t)
    x = e * (a * c + b * sn)
    v = e * ((b * wd - s * a) * c - (a * wd + s * b) * sn)
    return x, v, math.hypot(a, b)


def run(inst, h, n, names):
    """Times and an (n+1, len(names)) array of outputs: the initial values, then each step."""
    rows, times = [list(np.atleast_1d(inst.get(*names)))], [inst.time]
    for _ in range(n):
        inst.step(h)
        rows.append(list(np.atleast_1d(inst.get(*names))))
        times.append(inst.time)
    return np.array(times), np.array(rows)


def newton_crossings(inst, h, n):
    """Upward and downward zero crossings of z, each located to rounding with Newton on
    the FMU itself (rollback with get/set FMU state, then one step of the trial length)."""
    crossings = []
    for _ in range(n):
        state = inst.get_state()
        t0, z0 = inst.time, inst.get("z")
        inst.step(h)
        z1 = inst.get("z")
        if z0 * z1 < 0.0:
            dt = h * z0 / (z0 - z1)
            for _ in range(20):
                inst.set_state(state)
                inst.step(dt)
                z, v = inst.get("z", "zdot")
                ddt = -z / v
                dt += ddt
                if abs(ddt) < 1e-13 * h:
                    break
            crossings.append(t0 + dt)
            inst.set_state(state)
            inst.step(h)
        inst.free_state(state)
    return np.array(crossings)


def crossing_frequency(crossings):
    """Angular frequency from equally spaced zero crossings (spacing pi / w), least squares."""
    k = np.arange(len(crossings))
    slope = np.polyfit(k, crossings, 1)[0]
    return math.pi / slope


def rel(err, scale):
    """Largest |err| over ``scale``."""
    return float(np.max(np.abs(err)) / scale)


def relerr(got, expected):
    return abs(got - expected) / abs(expected)


def check(label, err, tol):
    """Assert err < tol and print the measured error (see it with pytest -s)."""
    print(f"ACCURACY {label}: {err:.2e} (tol {tol:.2e})")
    assert err < tol, f"{label}: error {err!r} >= {tol!r}"


# --- free response -------------------------------------------------------------------

M_D, K_D, ZETA_D = 2.0e-3, 50.0, 0.03
Z0, V0 = 1.5e-3, -0.07


def test_free_response_lumped(instantiate):
    inst = instantiate("DrivingBeam", model="lumped", mass=M_D, stiffness=K_D,
                       damping_ratio=ZETA_D, base_amplitude=0.0, z_start=Z0, zdot_start=V0)
    wn = math.sqrt(K_D / M_D)
    t, y = run(inst, 1e-3, 500, ("z", "zdot"))          # about 12.6 periods
    x, v, amp = damped_free(t, Z0, V0, wn, ZETA_D)
    check("free lumped z", rel(y[:, 0] - x, amp), 1e-9)
    check("free lumped zdot", rel(y[:, 1] - v, amp * wn), 1e-9)
    assert inst.get("m_eff") == pytest.approx(M_D, rel=1e-14)


def test_free_response_euler_bernoulli(instantiate):
    inst = instantiate("DrivingBeam", model="euler_bernoulli", mass=M_D, stiffness=K_D,
                       damping_ratio=ZETA_D, base_amplitude=0.0, z_start=Z0, zdot_start=V0)
    beam_mass = M_D * 140.0 / 33.0
    wn = BETA1**2 * math.sqrt(K_D / (3.0 * beam_mass))
    # the documented rounded constant gives the same frequency to its own precision
    assert wn == pytest.approx(1.875104**2 * math.sqrt(K_D / (3 * beam_mass)), rel=1e-6)
    assert inst.get("m_eff") == pytest.approx(beam_mass / 4.0, rel=1e-13)
    t, y = run(inst, 1e-3, 500, ("z", "zdot"))
    x, v, amp = damped_free(t, Z0, V0, wn, ZETA_D)
    check("free EB z", rel(y[:, 0] - x, amp), 1e-9)       # amplitude, frequency, phase
    check("free EB zdot", rel(y[:, 1] - v, amp * wn), 1e-9)
    # frequency on its own: zero crossings, spaced pi / wd for a damped oscillator
    inst2 = instantiate("DrivingBeam", model="euler_bernoulli", mass=M_D, stiffness=K_D,
                        damping_ratio=ZETA_D, base_amplitude=0.0, z_start=Z0, zdot_start=V0)
    wd = crossing_frequency(newton_crossings(inst2, 2e-3, 250))
    check("free EB frequency (zero crossings)", relerr(wd, wn * math.sqrt(1 - ZETA_D**2)),
          1e-9)
    # amplitude on its own: least squares on e^{-zeta wn t} (cos wd t, sin wd t)
    wd_exact = wn * math.sqrt(1 - ZETA_D**2)
    decay = np.exp(-ZETA_D * wn * t)
    basis = np.column_stack([decay * np.cos(wd_exact * t), decay * np.sin(wd_exact * t)])
    (fa, fb), *_ = np.linalg.lstsq(basis, y[:, 0], rcond=None)
    check("free EB amplitude", relerr(math.hypot(fa, fb), amp), 1e-9)
    # and it is not the lumped (Rayleigh) frequency
    assert abs(wn / math.sqrt(K_D / M_D) - 1) > 1e-2


# --- forced response -----------------------------------------------------------------

def test_forced_response_from_rest(instantiate):
    q_amp, wn = 1.0e-3, math.sqrt(K_D / M_D)
    w = 0.8 * wn
    f = w / (2 * math.pi)
    c = 2 * ZETA_D * math.sqrt(K_D * M_D)
    inst = instantiate("DrivingBeam", model="lumped", mass=M_D, stiffness=K_D,
                       damping_ratio=ZETA_D, base_excited=True, base_correction=False,
                       base_amplitude=q_amp,
                       base_frequency=f, z_start=0.0, zdot_start=0.0)
    period = 2 * math.pi / w
    t, y = run(inst, period / 50, 50 * 8, ("z", "zdot", "z_base", "zdot_base"))
    # zb = Im(Q e^{iwt}); steady state z = Im(Q H e^{iwt}), H = (k + icw)/(k - m w^2 + icw)
    zc = q_amp * (K_D + 1j * c * w) / (K_D - M_D * w**2 + 1j * c * w)
    zp = np.imag(zc * np.exp(1j * w * t))
    vp = np.imag(1j * w * zc * np.exp(1j * w * t))
    xh, vh, _ = damped_free(t, -zc.imag, -w * zc.real, wn, ZETA_D)   # from rest (absolute)
    amp = abs(zc)
    check("forced z", rel(y[:, 0] - (zp + xh), amp), 1e-9)
    check("forced zdot", rel(y[:, 1] - (vp + vh), amp * w), 1e-9)
    check("forced z_base", rel(y[:, 2] - q_amp * np.sin(w * t), q_amp), 1e-12)
    check("forced zdot_base", rel(y[:, 3] - q_amp * w * np.cos(w * t), q_amp * w), 1e-12)


def test_forced_response_euler_bernoulli(instantiate):
    """First mode: eta'' + 2 zeta w1 eta' + w1^2 eta = -I_1 zb'', z = zb + Phi(L) eta."""
    q_amp = 1.0e-3
    beam_mass = M_D * 140.0 / 33.0
    w1 = BETA1**2 * math.sqrt(K_D / (3.0 * beam_mass))
    shape_integral, _ = quad(eb_shape, 0.0, 1.0, epsabs=1e-13, epsrel=1e-13)
    i1, tip = shape_integral * math.sqrt(beam_mass), 2.0 / math.sqrt(beam_mass)
    w = 1.3 * w1
    inst = instantiate("DrivingBeam", model="euler_bernoulli", mass=M_D, stiffness=K_D,
                       damping_ratio=ZETA_D, base_excited=True, base_amplitude=q_amp,
                       base_frequency=w / (2 * math.pi), z_start=0.0, zdot_start=0.0)
    period = 2 * math.pi / w
    t, y = run(inst, period / 50, 50 * 8, ("z", "zdot"))
    eta = i1 * w**2 * q_amp / (w1**2 - w**2 + 2j * ZETA_D * w1 * w)     # phasor of eta
    zc = q_amp + tip * eta                                             # absolute tip
    zp = np.imag(zc * np.exp(1j * w * t))
    vp = np.imag(1j * w * zc * np.exp(1j * w * t))
    # homogeneous part of the tip motion, from rest (z = zdot = 0 absolute)
    xh, vh, _ = damped_free(t, -zc.imag, -w * zc.real, w1, ZETA_D)
    check("forced EB z", rel(y[:, 0] - (zp + xh), abs(zc)), 1e-9)
    check("forced EB zdot", rel(y[:, 1] - (vp + vh), w * abs(zc)), 1e-9)


# --- independence of the communication step ------------------------------------------

STEP_CASES = {
    "driving_lumped": ("DrivingBeam", dict(model="lumped", mass=M_D, stiffness=K_D)),
    "driving_eb": ("DrivingBeam", dict(model="euler_bernoulli", mass=M_D, stiffness=K_D)),
    "bimorph_lumped": ("PiezoBimorph", dict(model="lumped", base_excited=True,
                                            coupling=-1.5e-3, voltage_start=0.3)),
}


@pytest.mark.parametrize("case", list(STEP_CASES))
def test_step_size_independence(instantiate, case):
    name, params = STEP_CASES[case]
    params = dict(params, damping_ratio=0.03, base_amplitude=1e-3, base_frequency=17.0,
                  z_start=4e-4, zdot_start=0.05)
    names = ["z", "zdot", "energy_stored", "energy_dissipated", "work_base"]
    if name == "PiezoBimorph":
        names += ["voltage", "energy"]
    reference = None
    scales = None
    for h, horizon in ((1e-3, 1.0), (1e-4, 1.0), (1e-2, 1.0), (0.1, 1.0), (1e-5, 0.2)):
        inst = instantiate(name, **params)
        per_sample = round(0.1 / h)
        _, y = run(inst, h, round(horizon / h), names)
        samples = y[::per_sample]
        if reference is None:
            reference = samples
            scales = np.max(np.abs(reference), axis=0)
            continue
        err = np.max(np.abs(samples - reference[:len(samples)]) / scales, axis=0)
        for var, e in zip(names, err):
            check(f"step {case} h={h:g} vs 1e-3: {var}", e, 1e-9)


# --- directly excited bimorph: electromechanical FRF --------------------------------

M_P, K_P, ZETA_P, THETA, CP = 5.0e-3, 2.0e3, 0.02, -1.5e-3, 20.0e-9
C_P = 2 * ZETA_P * math.sqrt(K_P * M_P)
WN_P = math.sqrt(K_P / M_P)
Q_P = 1.0e-4


def bimorph_frf(w, r):
    """Phasors (Z relative tip, V voltage) for zb = Im(Q e^{iwt}):
    (-m w^2 + i c w + k) Z + theta V = m w^2 Q,  (i w Cp + 1/R) V = i w theta Z."""
    ye = 1j * w * CP + 1.0 / r
    z = M_P * w**2 * Q_P / (K_P - M_P * w**2 + 1j * C_P * w + THETA * 1j * w * THETA / ye)
    v = 1j * w * THETA * z / ye
    return z, v


def r_opt(w):
    return (1.0 / (w * CP)) * math.sqrt(((K_P - M_P * w**2)**2 + (C_P * w)**2)
                                        / ((K_P + THETA**2 / CP - M_P * w**2)**2
                                           + (C_P * w)**2))


def steady_run(instantiate, w, r, periods=10, per_period=40):
    """Run the FMU from the closed-form steady state; returns (t, y, Z, V)."""
    zc, vc = bimorph_frf(w, r)
    inst = instantiate("PiezoBimorph", model="lumped", mass=M_P, stiffness=K_P,
                       damping_ratio=ZETA_P, coupling=THETA, capacitance=CP, resistance=r,
                       base_excited=True, base_correction=False, base_amplitude=Q_P,
                       base_frequency=w / (2 * math.pi),
                       z_start=zc.imag, zdot_start=Q_P * w + w * zc.real,
                       voltage_start=vc.imag)
    period = 2 * math.pi / w
    t, y = run(inst, period / per_period, periods * per_period,
               ("z", "zdot", "voltage", "power", "energy"))
    return t, y, zc, vc


FREQUENCIES = (0.5 * WN_P, 1.02 * WN_P, 2.0 * WN_P)
RESISTANCES = (1.0e4, 1.0e5, 1.0e6)


@pytest.mark.parametrize("w", FREQUENCIES, ids=("below", "near", "above"))
@pytest.mark.parametrize("r", RESISTANCES, ids=("10k", "100k", "1M"))
def test_bimorph_frf(instantiate, w, r):
    t, y, zc, vc = steady_run(instantiate, w, r)
    e = np.exp(1j * w * t)
    z_abs = Q_P * np.sin(w * t) + np.imag(zc * e)
    zdot_abs = Q_P * w * np.cos(w * t) + np.imag(1j * w * zc * e)
    v = np.imag(vc * e)
    # the whole trajectory is the steady state
    label = f"FRF w/wn={w / WN_P:g} R={r:g}"
    check(f"{label} z", rel(y[:, 0] - z_abs, abs(Q_P + zc)), 1e-7)
    check(f"{label} zdot", rel(y[:, 1] - zdot_abs, w * abs(Q_P + zc)), 1e-7)
    check(f"{label} voltage", rel(y[:, 2] - v, abs(vc)), 1e-7)
    check(f"{label} power", rel(y[:, 3] - v**2 / r, abs(vc)**2 / r), 1e-7)
    # amplitude and phase of the voltage by least squares on sin, cos
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])
    (a, b), *_ = np.linalg.lstsq(basis, y[:, 2], rcond=None)
    fitted = a + 1j * b                 # v = Im(V e^{iwt}) = Re V sin + Im V cos
    check(f"{label} fitted phasor", abs(fitted - vc) / abs(vc), 1e-6)
    check(f"{label} fitted amplitude", relerr(abs(fitted), abs(vc)), 1e-6)
    check(f"{label} fitted phase (rad)", abs(np.angle(fitted / vc)), 1e-6)
    # average power over whole periods
    p_avg = y[-1, 4] / (t[-1] - t[0])
    check(f"{label} average power", relerr(p_avg, abs(vc)**2 / (2 * r)), 1e-6)


@pytest.mark.parametrize("w", FREQUENCIES, ids=("below", "near", "above"))
def test_bimorph_optimum_resistance(instantiate, w):
    ropt = r_opt(w)
    # the formula maximises the closed-form power |V|^2 / (2R)
    found = minimize_scalar(lambda lr: -abs(bimorph_frf(w, math.exp(lr))[1])**2
                            / (2 * math.exp(lr)),
                            bracket=(math.log(ropt) - 1, math.log(ropt) + 1),
                            options={"xtol": 1e-12})
    assert math.exp(found.x) == pytest.approx(ropt, rel=1e-5)
    powers = []
    for r in (0.8 * ropt, ropt, 1.25 * ropt):
        t, y, _, vc = steady_run(instantiate, w, r, periods=4)
        p = y[-1, 4] / (t[-1] - t[0])
        check(f"R_opt w/wn={w / WN_P:g} R/R_opt={r / ropt:g} power",
              relerr(p, abs(vc)**2 / (2 * r)), 1e-6)
        powers.append(p)
    assert powers[1] > powers[0] and powers[1] > powers[2], powers


# --- energy balance ------------------------------------------------------------------

def simpson(values, h):
    """Composite Simpson over an even number of intervals."""
    n = len(values) - 1
    assert n % 2 == 0 and n > 0
    return h / 3.0 * (values[0] + values[-1] + 4 * values[1:-1:2].sum()
                      + 2 * values[2:-1:2].sum())


@pytest.mark.parametrize("model", ["lumped", "euler_bernoulli"])
def test_bimorph_energy_balance(instantiate, model):
    m, k, zeta, r, q_amp, f, theta = 5.0e-3, 2.0e3, 0.03, 1.0e5, 1.0e-3, 80.0, -1.5e-3
    w = 2 * math.pi * f
    z0, v0, u0 = 2e-4, -0.1, 0.5
    inst = instantiate("PiezoBimorph", model=model, mass=m, stiffness=k, damping_ratio=zeta,
                       coupling=theta, capacitance=CP, resistance=r, base_excited=True,
                       backward_coupling=True, base_amplitude=q_amp, base_frequency=f,
                       z_start=z0, zdot_start=v0, voltage_start=u0,
                       base_correction=False)     # the hand formula below: a point mass
    h, n = 5e-5, 4000
    forces = np.zeros(n)
    forces[1000:1500] = 0.5
    forces[2500:2600] = -0.3
    impulse_step, impulse = 2000, 5e-4
    names = ("z", "zdot", "voltage", "energy", "energy_stored", "energy_dissipated",
             "work_base", "work_contact")
    rows = [inst.get(*names)]
    zdot_before = None
    for i in range(n):
        inst.set(f_contact=forces[i])
        if i == impulse_step:
            inst.set(impulse=impulse)
            zdot_before = inst.get("zdot")
        inst.step(h)
        if i == impulse_step:
            assert inst.get("impulse") == 0.0
        rows.append(inst.get(*names))
    y = np.array(rows)
    t = h * np.arange(n + 1)
    z, zdot, v, energy, stored, dissipated, work_base, work_contact = y.T

    assert abs(work_base[-1]) > 1e-4 and abs(work_contact[-1]) > 1e-6

    # independent Simpson integrals, segment by segment between input changes. On the
    # segment that starts with the impulse the first velocity sample is the one after
    # the jump, zdot_before + J / m_eff (the output at that index is the one before it).
    cuts = [0, 1000, 1500, 2000, 2500, 2600, n]
    zdot_after = zdot_before + impulse / inst.get("m_eff")

    def integral(integrand):
        total = 0.0
        for a, b in zip(cuts[:-1], cuts[1:]):
            zd = zdot[a:b + 1].copy()
            if a == impulse_step:
                zd[0] = zdot_after
            total += simpson(integrand(slice(a, b + 1), zd, forces[a]), h)
        return total

    harvested = integral(lambda s, zd, force: v[s]**2 / r)
    check(f"energy vs Simpson {model}", relerr(energy[-1], harvested), 1e-6)
    contact = (integral(lambda s, zd, force: force * zd)
               + impulse * 0.5 * (zdot_before + zdot_after))
    check(f"work_contact vs Simpson {model}", relerr(work_contact[-1], contact), 1e-6)

    if model == "lumped":
        zb, zbd = q_amp * np.sin(w * t), q_amp * w * np.cos(w * t)
        q = z - zb
        c = 2 * zeta * math.sqrt(k * m)
        stored_hand = 0.5 * m * zdot**2 + 0.5 * k * q**2 + 0.5 * CP * v**2
        check("energy_stored vs hand", rel(stored - stored_hand, np.max(stored_hand)), 1e-10)
        # base work: the base pushes on spring, damper and piezo with -(k q + c q' + theta v)
        base = integral(lambda s, zd, force: -zbd[s] * (k * q[s] + c * (zd - zbd[s])
                                                         + theta * v[s]))
        check("work_base vs Simpson", relerr(work_base[-1], base), 1e-6)
        damping = integral(lambda s, zd, force: c * (zd - zbd[s])**2)
        check("energy_dissipated vs Simpson", relerr(dissipated[-1], damping), 1e-6)

    # the FMU's own ledger balances: first up to the impulse, then over the whole run
    balance = work_base + work_contact - (stored - stored[0] + dissipated + energy)
    if model == "euler_bernoulli":
        # With a moving base, a tip impulse J changes the modal momentum I_1 dq' =
        # I_1 Phi(L) J = (4 lam / b) J, not J: the clamp supplies the rest impulsively and
        # does the work zb' (I_1 Phi(L) - 1) J, which belongs in work_base.
        gain = 2.0 * (2.0 * LAMBDA1 / BETA1)
        missing = q_amp * w * math.cos(w * impulse_step * h) * (gain - 1.0) * impulse
        print(f"EB impulse: balance jump {balance[impulse_step + 1] - balance[impulse_step]!r}"
              f", impulsive base work zb' (I_1 Phi(L) - 1) J = {missing!r}")
    check(f"energy balance {model} before the impulse",
          rel(balance[:impulse_step + 1], abs(work_base[-1])), 1e-6)
    check(f"energy balance {model}", rel(balance, abs(work_base[-1])), 1e-6)


# --- impulse -------------------------------------------------------------------------

IMPULSE_CASES = [("DrivingBeam", "lumped"), ("DrivingBeam", "euler_bernoulli"),
                 ("PiezoBimorph", "lumped"), ("PiezoBimorph", "euler_bernoulli")]


@pytest.mark.parametrize("name,model", IMPULSE_CASES)
def test_impulse(instantiate, name, model):
    m_eq = 2.0e-3 if name == "DrivingBeam" else 5.0e-3
    k = 50.0 if name == "DrivingBeam" else 2.0e3
    params = dict(model=model, mass=m_eq, stiffness=k, damping_ratio=0.02,
                  base_excited=True, base_amplitude=1e-3, base_frequency=13.0)
    names = ["z", "zdot"] + (["voltage"] if name == "PiezoBimorph" else [])
    h, n1, n2, j = 1e-3, 37, 300, 2e-4
    a = instantiate(name, z_start=3e-4, zdot_start=0.02, **params)
    for _ in range(n1):
        a.step(h)
    m_eff = a.get("m_eff")
    expected_m_eff = m_eq if model == "lumped" else m_eq * 140.0 / 33.0 / 4.0
    assert m_eff == pytest.approx(expected_m_eff, rel=1e-13)
    t1, start = a.time, a.get(*names)
    a.set(impulse=j)
    assert a.get("impulse") == j
    extra = {"voltage_start": start[2]} if name == "PiezoBimorph" else {}
    b = instantiate(name, start_time=t1, z_start=start[0], zdot_start=start[1] + j / m_eff,
                    **extra, **params)
    assert b.get("zdot") == pytest.approx(start[1] + j / m_eff, rel=1e-15)
    _, ya = run_consuming(a, h, n2, names)
    _, yb = run(b, h, n2, names)
    scale = np.max(np.abs(yb), axis=0)
    check(f"impulse {name} {model}", np.max(np.abs(ya[1:] - yb[1:]) / scale), 1e-12)
    # the impulse made a difference (compared with no impulse at all)
    c = instantiate(name, start_time=t1, z_start=start[0], zdot_start=start[1], **extra,
                    **params)
    _, yc = run(c, h, n2, names)
    assert np.max(np.abs(yc[1:] - yb[1:]) / scale) > 1e-3


def run_consuming(inst, h, n, names):
    """Like ``run`` but checks that the impulse input reads 0 after every step."""
    rows, times = [inst.get(*names)], [inst.time]
    for _ in range(n):
        inst.step(h)
        assert inst.get("impulse") == 0.0
        rows.append(inst.get(*names))
        times.append(inst.time)
    return np.array(times), np.array(rows)


# --- Euler-Bernoulli constants -------------------------------------------------------

def test_euler_bernoulli_constants(instantiate):
    """The first mode without a tip mass (euler_bernoulli.FirstMode, r = 0: its eigenvalue,
    shape constant and Gauss-Legendre normalisation) against the closed forms."""
    assert BETA1 == pytest.approx(1.8751040687, abs=1e-10)
    assert euler_bernoulli.BETA1 == pytest.approx(BETA1, rel=1e-14)
    assert LAMBDA1 == pytest.approx(0.7340955, abs=1e-7)
    beam_mass, length = 3.7e-3, 0.061
    mode = euler_bernoulli.FirstMode(beam_mass, length)
    assert mode.beta == euler_bernoulli.BETA1
    assert mode.sigma == pytest.approx(LAMBDA1, rel=1e-13)
    # shape: tip value 2, mass normalised with C = 1/sqrt(m L): int_0^1 shape^2 = 1
    assert eb_shape(1.0) == pytest.approx(2.0, rel=1e-12)
    assert mode.unnormalised(1.0) == pytest.approx(2.0, rel=1e-12)
    norm, _ = quad(lambda x: eb_shape(x)**2, 0.0, 1.0, epsabs=1e-13, epsrel=1e-13)
    assert norm == pytest.approx(1.0, rel=1e-10)
    integral, _ = quad(eb_shape, 0.0, 1.0, epsabs=1e-13, epsrel=1e-13)
    assert integral == pytest.approx(0.7829917, abs=1e-7)
    assert integral == pytest.approx(2 * LAMBDA1 / BETA1, rel=1e-12)
    assert mode.tip_amplitude == pytest.approx(2.0 / math.sqrt(beam_mass), rel=1e-12)
    assert mode.participation == pytest.approx(integral * math.sqrt(beam_mass), rel=1e-10)
    assert mode.participation == pytest.approx(0.7829917 * math.sqrt(beam_mass), rel=1e-7)
    # slope at the tip: numerical derivative of the shape, C/L
    slope = (eb_shape(1.0 + 1e-5) - eb_shape(1.0 - 1e-5)) / 2e-5
    assert eb_shape_slope(1.0) == pytest.approx(slope, rel=1e-8)
    assert mode.tip_slope == pytest.approx(
        eb_shape_slope(1.0) / (math.sqrt(beam_mass) * length), rel=1e-12)
    # the shape solves the clamped-free problem: Phi(0) = Phi'(0) = Phi''(1) = Phi'''(1) = 0
    b, lam = BETA1, LAMBDA1
    assert abs(math.cosh(b) + math.cos(b) - lam * (math.sinh(b) + math.sin(b))) < 1e-12
    assert abs(math.sinh(b) - math.sin(b) - lam * (math.cosh(b) + math.cos(b))) < 1e-12

    # omega_1 of the documented default driving beam (variables.py): L = 50 mm,
    # b = 10 mm, t = 0.5 mm, rho = 1200 kg/m^3, Y = 2.5 GPa
    L, w, th, rho, y = 0.05, 0.01, 5e-4, 1200.0, 2.5e9
    yi = y * w * th**3 / 12.0
    mass = rho * w * th * L
    omega1 = BETA1**2 * math.sqrt(yi / (mass / L * L**4))
    assert omega1 == pytest.approx(3.5160 * th / L**2 * math.sqrt(y / (12 * rho)), rel=1e-4)
    assert euler_bernoulli.FirstMode(mass, L).natural_frequency(yi) == pytest.approx(
        omega1, rel=1e-13)
    geometry = dict(parameters_from="geometry", length=L, width=w, thickness=th, density=rho,
                    youngs_modulus=y, damping_ratio=0.0, base_amplitude=0.0, z_start=1e-3)
    inst = instantiate("DrivingBeam", model="euler_bernoulli", **geometry)
    assert inst.get("m_eff") == pytest.approx(mass / 4.0, rel=1e-13)
    period = 2 * math.pi / omega1
    found = crossing_frequency(newton_crossings(inst, period / 16, 16 * 20))
    check("EB geometry omega_1 (FMU)", relerr(found, omega1), 1e-10)
    # the lumped model from the same geometry: m_eq = 33/140 M, k = 3 YI / L^3
    inst = instantiate("DrivingBeam", model="lumped", **geometry)
    assert inst.get("m_eff") == pytest.approx(RAYLEIGH * mass, rel=1e-13)
    found = crossing_frequency(newton_crossings(inst, period / 16, 16 * 20))
    check("lumped geometry frequency (FMU)",
          relerr(found, math.sqrt(3 * yi / L**3 / (RAYLEIGH * mass))), 1e-10)


# --- lumped formulas of the reference bimorph ---------------------------------------

EPS0 = 8.854e-12
REFERENCE_BIMORPH = dict(length=50.8e-3, width=31.8e-3, piezo_thickness=0.26e-3,
                         substrate_thickness=0.14e-3, piezo_density=7800.0,
                         substrate_density=9000.0, piezo_youngs_modulus=66e9,
                         substrate_youngs_modulus=105e9, d31=-190e-12,
                         permittivity_t=1500 * EPS0 + (190e-12)**2 * 66e9)


def hand_bimorph():
    """docs/design.md formulas with the numbers written out (Erturk & Inman 2009 bimorph)."""
    # k_p = b [Y_s t_s^3 + Y_p (8 t_p^3 + 12 t_p^2 t_s + 6 t_s^2 t_p)] / (4 L^3)
    substrate = 105e9 * 0.14e-3**3                                   # 0.28812
    piezo = 66e9 * (8 * 0.26e-3**3 + 12 * 0.26e-3**2 * 0.14e-3 + 6 * 0.14e-3**2 * 0.26e-3)
    k_p = 31.8e-3 * (substrate + piezo) / (4 * 50.8e-3**3)
    # m_p = (33/140) (2 rho_p t_p + rho_s t_s) b L
    m_p = 33.0 / 140.0 * (2 * 7800 * 0.26e-3 + 9000 * 0.14e-3) * 31.8e-3 * 50.8e-3
    # theta = 3 e31 b (t_s + t_p) / (4 L), e31 = d31 Y_p = -12.54 C/m^2
    e31 = -190e-12 * 66e9
    theta = 3 * e31 * 31.8e-3 * (0.14e-3 + 0.26e-3) / (4 * 50.8e-3)
    # C_p = eps33S b L / (2 t_p), eps33S = 1500 eps0
    c_p = 1500 * EPS0 * 31.8e-3 * 50.8e-3 / (2 * 0.26e-3)
    return k_p, m_p, theta, c_p


def test_reference_bimorph_lumped(instantiate):
    k_p, m_p, theta, c_p = hand_bimorph()
    # the arithmetic above, evaluated once by hand
    assert k_p == pytest.approx(1157.1622, rel=1e-7)
    assert m_p == pytest.approx(2.0242386e-3, rel=1e-7)
    assert theta == pytest.approx(-2.3549528e-3, rel=1e-7)
    assert c_p == pytest.approx(4.1258959e-8, rel=1e-7)

    model = piezo_bimorph("lumped", damping_ratio=0.0, resistance=1.0,
                          geometry=BimorphGeometry(**REFERENCE_BIMORPH))
    assert model.stiffness_q == pytest.approx(k_p, rel=1e-12)
    assert model.mass_q == pytest.approx(m_p, rel=1e-12)
    assert model.electrical.theta == pytest.approx(theta, rel=1e-12)
    assert model.electrical.capacitance == pytest.approx(c_p, rel=1e-12)

    inst = instantiate("PiezoBimorph", model="lumped", parameters_from="geometry",
                       damping_ratio=0.0, resistance=1.0, base_excited=False, z_start=1e-4,
                       **REFERENCE_BIMORPH)
    assert inst.get("m_eff") == pytest.approx(m_p, rel=1e-12)
    wn = math.sqrt(k_p / m_p)
    period = 2 * math.pi / wn
    found = crossing_frequency(newton_crossings(inst, period / 16, 16 * 20))
    check("reference bimorph short-circuit frequency (FMU)", relerr(found, wn), 1e-6)


def test_reference_bimorph_euler_bernoulli():
    """First mode of the same bimorph: omega_1 = b^2 sqrt(YI/(m L^4)), theta from Phi'(L)."""
    b, L, tp, ts = 31.8e-3, 50.8e-3, 0.26e-3, 0.14e-3
    yi = b * (105e9 * ts**3 + 66e9 * (8 * tp**3 + 12 * tp**2 * ts + 6 * ts**2 * tp)) / 12
    mass = (2 * 7800 * tp + 9000 * ts) * b * L
    omega1 = BETA1**2 * math.sqrt(yi / (mass * L**3))
    phi_slope = eb_shape_slope(1.0) / (math.sqrt(mass) * L)
    theta = -190e-12 * 66e9 * b * (ts + tp) / 2 * phi_slope
    model = piezo_bimorph("euler_bernoulli", damping_ratio=0.0, resistance=1.0,
                          geometry=BimorphGeometry(**REFERENCE_BIMORPH))
    assert model.natural_frequency == pytest.approx(omega1, rel=1e-12)
    assert model.electrical.theta == pytest.approx(theta, rel=1e-12)
    assert model.effective_tip_mass == pytest.approx(mass / 4, rel=1e-12)
