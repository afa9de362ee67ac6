"""ImpactController FMU against the closed-form in-line slider crank written out here."""
import math

import numpy as np
import pytest

DEFAULT = dict(pinion_radius=2.0e-3 / (math.pi / 2), crank_radius=1.0e-3, rod_length=1.0e-3,
               crank_offset=0.0, crank_angle_at_rest=-math.pi / 2, lever_gain=2.0,
               engage_offset=3.0e-3)
OFFSET = dict(pinion_radius=1.3e-3, crank_radius=0.8e-3, rod_length=2.1e-3,
              crank_offset=0.35e-3, crank_angle_at_rest=-1.1, lever_gain=1.7,
              engage_offset=0.9e-3)


def check(label, err, tol):
    print(f"ACCURACY {label}: {err:.2e} (tol {tol:.2e})")
    assert err < tol, f"{label}: error {err!r} >= {tol!r}"


def slider_crank_offset(zb, g):
    """phi = phi0 + zb / r_p; s = r cos phi + sqrt(l^2 - (r sin phi - e)^2);
    x = G (s(phi) - s(phi0))."""
    r, l, e = g["crank_radius"], g["rod_length"], g["crank_offset"]

    def s(phi):
        # l = r, e = 0 closes exactly at phi = +-pi/2; rounding may dip below 0 there
        return r * math.cos(phi) + math.sqrt(max(l**2 - (r * math.sin(phi) - e)**2, 0.0))

    phi0 = g["crank_angle_at_rest"]
    return g["lever_gain"] * (s(phi0 + zb / g["pinion_radius"]) - s(phi0))


@pytest.mark.parametrize("geometry", [DEFAULT, OFFSET], ids=["default", "offset"])
def test_kinematics(instantiate, geometry):
    params = {} if geometry is DEFAULT else geometry
    inst = instantiate("ImpactController", **params)
    stroke = 2 * geometry["lever_gain"] * geometry["crank_radius"]
    worst_x, engaged_seen = 0.0, set()
    for i, zb in enumerate(np.linspace(-4.5e-3, 4.5e-3, 181)):
        inst.set(z_base=zb)
        x_now, engaged_now = inst.get("x", "engaged")      # direct feedthrough
        expected = slider_crank_offset(zb, geometry)
        worst_x = max(worst_x, abs(x_now - expected) / stroke)
        margin = expected - geometry["engage_offset"]
        if abs(margin) > 1e-12 * stroke:
            assert engaged_now == (margin > 0), (zb, expected)
            engaged_seen.add(engaged_now)
        inst.step(1e-3)                                     # and after a step
        assert inst.get("x", "engaged") == [x_now, engaged_now]
    check(f"slider crank x ({'default' if geometry is DEFAULT else 'offset'})",
          worst_x, 1e-12)
    assert engaged_seen == {True, False}


def test_default_design_values(instantiate):
    """Defaults: zb = +2 mm turns the crank by +pi/2 to top dead centre, x = G (r + l)."""
    inst = instantiate("ImpactController")
    inst.set(z_base=2.0e-3)
    assert inst.get("x") == pytest.approx(2.0 * 2.0e-3, rel=1e-12)
    assert inst.get("engaged") is True
    for zb in (0.0, -1.0e-3, -2.0e-3):              # the slider dwells at s = 0 for zb <= 0
        inst.set(z_base=zb)
        assert abs(inst.get("x")) < 1e-18
        assert inst.get("engaged") is False


def test_engaged_once_per_cycle(instantiate):
    q_amp, f, cycles, per_cycle = 2.0e-3, 7.0, 10, 2000
    inst = instantiate("ImpactController")
    h = 1.0 / (f * per_cycle)
    t = np.arange(cycles * per_cycle + 1) * h
    engaged = []
    for ti in t:
        inst.set(z_base=q_amp * math.sin(2 * math.pi * f * ti))
        engaged.append(inst.get("engaged"))
        inst.step(h)
    engaged = np.array(engaged, dtype=bool)
    rises = np.nonzero(~engaged[:-1] & engaged[1:])[0] + 1
    falls = np.nonzero(engaged[:-1] & ~engaged[1:])[0] + 1
    assert not engaged[0] and not engaged[-1]
    assert len(rises) == cycles and len(falls) == cycles
    assert np.all(falls > rises)
    # windows centred on the upper turning points t_k = (k + 1/4) / f
    # each edge lies between two samples: take the middle (error <= h/2 per edge)
    on = 0.5 * (t[rises - 1] + t[rises])
    off = 0.5 * (t[falls - 1] + t[falls])
    peaks = (np.arange(cycles) + 0.25) / f
    check("engaged window centre (s)", float(np.max(np.abs(0.5 * (on + off) - peaks))),
          0.51 * h)
    # with the defaults x = 4 mm sin(pi zb / (2 Q)), engaged while x >= x_engage, i.e.
    # while sin(Omega t) >= (2 / pi) asin(x_engage / 4 mm)
    threshold = 2.0 / math.pi * math.asin(DEFAULT["engage_offset"] / 4.0e-3)
    width = (math.pi - 2 * math.asin(threshold)) / (2 * math.pi * f)
    check("engaged window width (s)", float(np.max(np.abs(off - on - width))), 1.01 * h)


def test_state_saved_right_after_a_set_holds_the_outputs_of_that_input(instantiate):
    """The outputs follow z_base when read or when the state is saved: a state saved before
    any read restores x and engaged of the z_base set before it."""
    inst = instantiate("ImpactController")
    inst.set(z_base=1.9e-3)
    saved = inst.get_state()                         # no read since the set
    inst.set(z_base=-1.0e-3)
    assert inst.get("engaged") is False
    inst.set_state(saved)
    x, engaged = inst.get("x", "engaged")
    assert x == pytest.approx(slider_crank_offset(1.9e-3, DEFAULT), rel=1e-12)
    assert engaged is True
    inst.free_state(saved)
