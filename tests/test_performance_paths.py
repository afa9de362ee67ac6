"""The fast paths of the master and the FMUs give the numbers of the plain paths.

Issue 13's impact-rich run (benchmarks/impact_rich.toml, 0.4 s, 20 impacts):
  * clear steps (no saved state of their own, ``Master._clear_step``) and their re-runs from
    the anchor give exactly, bit for bit, the run in which every step saves its state
    (the search near contacts, the default); with ``simulation.predict_events``, predicted
    steps whose bound fails are re-run and searched, with the same impacts;
  * impact times agree with the exact event-driven reference (matrix exponentials of the
    coupled flow, ``analysis.trajectory.EventSimulation``) to 1e-13 s;
  * batched output reads (``FmuInstance.read``) return what single getReal calls return,
    an event search's (``read_few``) reads the tips alone, and an FMU the configuration does
    not use (the controller in bounce mode) is absent; inputs are set in one fmi2SetReal
    whose refusal is named; instances of one FMU share its library, not their state;
  * an event search reads every point it steps to (no re-step that a rollback follows);
  * the inputs a search point's step passes on (an external base) wait until the FMUs go
    on from there, with the run of passing them on every time;
  * a beam FMU steps the same bits whatever step lengths came before (a state restored in
    another instance continues identically).
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from impact_rich import assert_exact_impact_times, run, short_config
from piezofmu.cosim import master as master_module
from piezofmu.cosim import prediction, search
from piezofmu.cosim.instance import FmuError
from piezofmu.cosim.master import Master
from piezofmu.run.config import load_config
from piezofmu.run.wiring import fmu_parameters


CHIRP = Path(__file__).resolve().parent.parent / "examples" / "model1_chirp.toml"


def same_run(a, b):
    assert np.array_equal(a.impacts, b.impacts)
    assert a.timeseries.keys() == b.timeseries.keys()
    for column, values in a.timeseries.items():
        assert np.array_equal(values, b.timeseries[column]), column


@pytest.fixture(scope="module")
def saved_every_step(fmu_dir):
    """The reference: every step saves its own state (the clear-step path switched off)."""
    patch = pytest.MonkeyPatch()
    patch.setattr(Master, "_clear_step", lambda self, h: False)
    try:
        return run(fmu_dir, short_config())
    finally:
        patch.undo()


def test_clear_steps_give_the_run_of_saved_steps(fmu_dir, saved_every_step):
    fast = run(fmu_dir, short_config())
    stats = fast.summary["statistics"]
    assert stats["clear_steps"] > 0.5 * stats["communication_steps"]
    assert saved_every_step.summary["statistics"]["clear_steps"] == 0
    same_run(fast, saved_every_step)


def test_re_runs_from_the_anchor_give_the_same_run(fmu_dir, saved_every_step,
                                                   monkeypatch):
    """With no bound on |g''| for taking a clear step (g > 0 and g + g' h > 0 alone) many
    clear steps find a possible contact at their end and are re-run from their anchor:
    still the same numbers."""
    monkeypatch.setattr(Master, "_clear_by_bound",
                        lambda self, g0, r0, h: search.stays_open(g0, r0, h, 0.0, 0.0))
    replayed = run(fmu_dir, short_config())
    assert replayed.summary["statistics"]["replays"] >= 5
    same_run(replayed, saved_every_step)


def test_predicted_steps_re_run_where_their_bound_fails(fmu_dir, saved_every_step,
                                                        monkeypatch):
    """With a bound on |g^(N)| far too small, predicted steps find it broken at their end,
    are re-run from their anchor and left to the search: the impacts stay those of the
    run whose bound held, to 1e-12 s."""
    monkeypatch.setattr(prediction, "MARGIN", 1e-3)
    replayed = run(fmu_dir, short_config(**{"simulation.predict_events": True}))
    stats = replayed.summary["statistics"]
    assert stats["replays"] >= 5 and stats["predicted_steps"] > 0
    assert len(replayed.impacts) == len(saved_every_step.impacts)
    assert np.max(np.abs(replayed.impacts["t"] - saved_every_step.impacts["t"])) < 1e-12


def test_inputs_of_search_points_passed_on_lazily_give_the_same_run(fmu_dir, monkeypatch):
    """With an external base (BaseExcitation's a_base and its slope held on both beams),
    a search point's step leaves its inputs waiting until the FMUs go on from there (the
    beams' outputs depend on no input): fewer sets, the run of passing them on every time
    bit for bit."""
    config = load_config(CHIRP, {"simulation.stop_time_s": 0.3})
    passed = []
    propagate = Master._propagate
    monkeypatch.setattr(Master, "_propagate", lambda self: passed.append(1) or propagate(self))
    lazy = run(fmu_dir, config)
    lazy_count = len(passed)
    monkeypatch.setattr(master_module, "_independent", lambda links: False)
    passed.clear()
    eager = run(fmu_dir, config)
    stats = eager.summary["statistics"]
    assert stats["rollbacks"] > 100 and len(eager.impacts) > 5
    assert lazy_count < len(passed) - 100
    same_run(lazy, eager)


def test_an_event_search_reads_every_point_it_steps_to(fmu_dir, monkeypatch):
    """Inside an event search every point the FMUs are rolled back and stepped to is read
    before the next rollback, but the last, where the search leaves them: a re-step to an
    interval's end that another rollback follows (a part ruled out by the bound needs
    the FMUs nowhere) would be a wasted doStep."""
    calls = []
    for name in ("_go", "_signed"):
        original = getattr(Master, name)
        monkeypatch.setattr(Master, name, lambda self, *args, _call=original, _name=name:
                            calls.append(_name) or _call(self, *args))
    search, depth = Master._search, []

    def searching(self, *args):      # one search from its start to its end (not recursions)
        calls.append("search") if not depth else None
        depth.append(1)
        try:
            return search(self, *args)
        finally:
            depth.pop()
            calls.append("end") if not depth else None
    monkeypatch.setattr(Master, "_search", searching)
    config = load_config(CHIRP, {"simulation.stop_time_s": 0.3})
    run(fmu_dir, config)
    searches = " ".join(calls).split("search")[1:]
    assert len(searches) > 30
    assert sum(1 for s in searches if s.split("end")[0].count("_go") > 2) > 20   # that probe
    for search in searches:
        inside = search.split("end")[0].split()
        assert ("_go", "_go") not in set(zip(inside, inside[1:]))


def test_the_first_guess_interpolates_the_earlier_points_of_the_free_flight():
    """The Hermite interpolant of g, g' at four points is the septic through them (a septic
    is reproduced), and its zero in the bracket is found by Newton from a start; None
    where Newton leaves the bracket."""
    p = np.polynomial.Polynomial([2e-4, -0.3, -40.0, 3e3, 5e4, -2e6, 1e8, -4e10])
    dp = p.deriv()
    points = [(t, p(t), dp(t)) for t in (-2e-3, -1e-3, 0.0, 1.0e-3)]
    at = search._hermite(points)
    for t in np.linspace(-2e-3, 1.0e-3, 13):
        value, slope = at(t)
        assert value == pytest.approx(p(t), rel=1e-9, abs=1e-18)
        assert slope == pytest.approx(dp(t), rel=1e-9, abs=1e-15)
    root = min(r.real for r in p.roots() if abs(r.imag) < 1e-12 and 0.0 < r.real < 1e-3)
    assert search._interpolated_zero(points, 5e-4, 0.0, 1.0e-3) == \
        pytest.approx(root, abs=1e-16)
    assert search._interpolated_zero(points, 5e-4, 0.0, 0.5 * root) is None


@pytest.mark.parametrize("omega_h, used", [(0.3, True), (1.0, True), (4.0, False)])
def test_earlier_points_far_apart_for_the_gap_give_no_first_guess(omega_h, used):
    """g = cos(w t) - 0.3 at both ends of a step and at the two steps' starts before, Newton
    from the secant's zero as in the search: with w h = 0.3 or 1 the septic through them is
    closer to the zero than the cubic of the ends and is the first guess; in this case with
    w h = 4 its series in the points does not converge, it is worse than the cubic, and none
    is given (the search takes the cubic's; before, the septic's). A heuristic, not a rule:
    for a pure cosine near w h = 3 it also refuses septics that are better (model I at
    10 ms steps is the case it is for: the next test)."""
    w, h = omega_h / 1e-3, 1e-3
    zero = math.acos(0.3) / w
    start = zero - 0.4 * h                   # the step in which g reaches zero

    def point(t):
        return t, math.cos(w * t) - 0.3, -w * math.sin(w * t)
    lo, hi = point(start), point(start + h)
    points = [lo, hi, point(start - h), point(start - 2 * h)]
    cubic = search._hermite_zero(*lo, *hi)
    guess = search._interpolated_zero(points, start + lo[1] / (lo[1] - hi[1]) * h, start,
                                      start + h)
    if used:
        assert abs(guess - zero) < abs(cubic - zero)
        return
    at = search._hermite(points)            # the septic's zero: its first sign change
    septic = next(start + h * s for s in np.linspace(0.0, 1.0, 100001)
                  if at(start + h * s)[0] <= 0.0)
    assert guess is None and abs(cubic - zero) < abs(septic - zero)


def test_model1_at_10ms_locates_its_impacts_with_no_more_iterations_than_the_cubic(fmu_dir):
    """Model I at 10 ms steps (earlier points 10 and 20 ms back, beyond the bimorph's
    120 Hz): the search takes the earlier points only where they converge; 34 root
    iterations for 17 impacts, against 35 from the cubic alone and 39 from the earlier
    points everywhere."""
    example = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"
    result = run(fmu_dir, load_config(example, {"simulation.stop_time_s": 2.0,
                                                "simulation.output_interval_s": 0.01,
                                                "simulation.max_step_s": 0.01}))
    assert len(result.impacts) == 17
    assert result.summary["statistics"]["root_iterations"] <= 35


def test_an_impact_is_located_in_about_two_steps(fmu_dir, monkeypatch):
    """On the impact-rich run at 1 ms, the first guess from g, g' at both ends and at the
    two communication points before (the same free flight) is about 2e-10 s off (the cubic
    Hermite zero of both ends alone: about 2e-7 s), so Newton's step from it is taken
    without another evaluation: two steps from the saved state per impact (2.9 from the
    cubic's guess), the impacts still the exact reference's."""
    points = []
    go, locate = Master._go, Master._locate

    def counting(self, *args):
        points.append(1)
        return go(self, *args)

    def locating(self, *args):
        monkeypatch.setattr(Master, "_go", counting)
        try:
            return locate(self, *args)
        finally:
            monkeypatch.setattr(Master, "_go", go)
    monkeypatch.setattr(Master, "_locate", locating)
    result = run(fmu_dir, short_config())
    assert len(points) <= 2.3 * len(result.impacts)     # 43 for 20 (61 from the cubic)
    assert_exact_impact_times(result)


def test_a_master_state_keeps_the_earlier_points_of_the_free_flight(instantiate):
    """A checkpoint's master state carries ``_past`` (the first guess's earlier points), so
    a resumed run locates its next impact from the same points, the same bits."""
    params = fmu_parameters(short_config())

    class NoRows:
        def row(self, master, event):
            pass

    def master():
        return Master(instantiate("DrivingBeam", **params["driving"]),
                      instantiate("PiezoBimorph", **params["piezo"]),
                      master_module.Settings(mode="bounce", restitution=0.8, rest_gap=2e-3),
                      NoRows())
    first = master()
    first.run(5e-3)
    assert len(first._past) == 2 and first._past[-1][0] == pytest.approx(4e-3)
    second = master()
    second.set_state(json.loads(json.dumps(first.get_state())))
    assert second._past == first._past


def test_impact_times_match_the_exact_reference(saved_every_step):
    assert_exact_impact_times(saved_every_step)


def test_bounce_mode_has_no_controller(saved_every_step):
    assert not any(column.startswith("controller.") for column in saved_every_step.timeseries)


def test_batched_outputs_equal_single_reads(instantiate):
    params = fmu_parameters(short_config())["piezo"]
    piezo = instantiate("PiezoBimorph", **params)
    piezo.set(impulse=1e-4)
    piezo.step(1.3e-3)
    names = ["z", "zdot", "voltage", "power", "energy", "energy_stored", "work_contact"]
    batched = piezo.get(*names)
    single = [piezo.fmu.getReal([piezo.vr(name)])[0] for name in names]
    assert batched == single
    assert piezo.get("zdot") != 0.0 and piezo.get("work_contact") > 0.0


def test_read_few_reads_the_tips_alone_until_a_row_needs_more(instantiate):
    """``read_few`` (an event search's read): z and zdot in one getReal of those two, the
    values single getReal calls give, in ``read()``'s layout; the full batch once read
    serves it; a step makes both stale."""
    params = fmu_parameters(short_config())["piezo"]
    piezo = instantiate("PiezoBimorph", **params)
    tips = piezo.few("z", "zdot")
    piezo.slots("voltage", "energy")            # a recorder's outputs join the batch
    calls = []
    get_real = piezo._get_real
    piezo._get_real = lambda *args: calls.append(args[2]) or get_real(*args)
    for _ in range(2):
        piezo.set(impulse=1e-4)
        piezo.step(1.3e-3)
        few = piezo.read_few()
        assert calls[-1] == 2 and piezo.read_few() is few      # one read of two values
        assert [few[slot] for slot in tips] == \
            [piezo.fmu.getReal([piezo.vr(name)])[0] for name in ("z", "zdot")]
        assert few[tips[1]] != 0.0 and sum(value is None for value in few) == len(few) - 2
        full = piezo.read()
        assert calls[-1] == len(full) and piezo.read_few() is full
        assert [full[slot] for slot in tips] == [few[slot] for slot in tips]
    assert calls == [2, len(full)] * 2


def test_setting_an_input_no_output_depends_on_keeps_the_batched_read(instantiate):
    """An impulse or a held force (no output depends on them: the model structure's empty
    dependencies) leaves the batch read before (no getReal: the values single reads give
    after the set); the controller's z_base, which its output x depends on, is read again."""
    piezo = instantiate("PiezoBimorph", **fmu_parameters(short_config())["piezo"])
    piezo.slots("z", "zdot", "energy")
    piezo.set(impulse=1e-4)
    piezo.step(1.3e-3)
    before = piezo.read()
    assert before[1] != 0.0
    calls = []
    get_real = piezo._get_real
    piezo._get_real = lambda *args: calls.append(args[2]) or get_real(*args)
    piezo.set(impulse=1e-4)
    piezo.set(f_contact=0.5)
    assert piezo.read() is before and calls == []
    assert before == [piezo.fmu.getReal([piezo.vr(name)])[0] for name in ("z", "zdot",
                                                                           "energy")]
    controller = instantiate("ImpactController")
    assert "z_base" not in controller.inert_inputs
    x = controller.get("x")
    controller.set(z_base=1e-3)
    assert controller.get("x") != x


def test_set_reals_in_one_fmi2SetReal_and_its_refusal_named(instantiate):
    """``FmuInstance.set`` sets its Reals in one fmi2SetReal straight through ctypes; a
    refusal is an FmuError naming the call and carrying the FMU's message, and leaves the
    inputs as they were (the FMU sets nothing of a refused call)."""
    beam = instantiate("DrivingBeam", **fmu_parameters(short_config())["driving"])
    beam.set(f_contact=0.25, impulse=1e-5)
    inputs = [beam.vr("f_contact"), beam.vr("impulse")]
    assert beam.fmu.getReal(inputs) == [0.25, 1e-5]
    with pytest.raises(FmuError, match=r"^FMU '.*': setReal\(f_contact, impulse\) failed: "
                                       r".*fmi2SetReal: impulse must be a finite Real, got "
                                       r"inf; nothing was set$"):
        beam.set(f_contact=1.0, impulse=math.inf)
    assert beam.fmu.getReal(inputs) == [0.25, 1e-5]
    with pytest.raises(KeyError, match="has no variable 'bogus'"):
        beam.set(bogus=1.0)


def test_instances_of_one_fmu_share_its_library_not_their_state(instantiate):
    """One fmpy FMU2Slave per extracted FMU is copied per instance: the library and its
    typed functions are shared, the component is each instance's own."""
    params = fmu_parameters(short_config())["driving"]
    a = instantiate("DrivingBeam", **params)
    b = instantiate("DrivingBeam", **dict(params, z_start=1e-4))
    assert a.fmu.dll is b.fmu.dll and a.fmu._functions is b.fmu._functions
    assert a.fmu.component != b.fmu.component and a.fmu.instanceName != b.fmu.instanceName
    assert (a.get("z"), b.get("z")) == (0.0, 1e-4)
    a.step(1e-3)
    assert b.get("z") == 1e-4 and a.get("z") != 0.0


def test_step_bits_do_not_depend_on_earlier_step_lengths(instantiate):
    params = fmu_parameters(short_config())["driving"]
    seasoned, fresh = instantiate("DrivingBeam", **params), instantiate("DrivingBeam", **params)
    for h in (1e-3, 1e-3, 3.7e-4, 1e-3):       # 1 ms known to one, new to the other
        seasoned.step(h)
    state = seasoned.get_state()
    fresh.set_state(fresh.deserialize(seasoned.serialize(state), state[1]))
    for instance in (seasoned, fresh):
        instance.step(1e-3)
    names = ("z", "zdot", "energy_stored", "energy_dissipated", "work_base")
    assert seasoned.get(*names) == fresh.get(*names)
    seasoned.free_state(state)


def test_a_recorder_refuses_a_sink_whose_columns_are_in_another_order():
    """Rows reach the store as tuples: a store that orders its columns otherwise would get
    every value shifted into another column, so the recorder refuses it."""
    from types import SimpleNamespace

    from piezofmu.cosim.record import Recorder
    sink = SimpleNamespace(columns=["time", "contact.force", "event"], event_code={})
    with pytest.raises(ValueError, match="differ from the sink"):
        Recorder(None, {}, sink=sink)
    Recorder(None, {}, sink=SimpleNamespace(columns=["time", "event", "contact.force"],
                                            event_code={}))
