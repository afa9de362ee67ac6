"""The master algorithm: two beam FMUs in contact, with impacts handled exactly.

The master is general over FMUs that follow the contact interface (outputs ``z``, ``zdot``,
``m_eff``; inputs ``impulse``, ``f_contact``): ``lower`` is the striking tip (the driving
beam), ``upper`` the struck one; an optional ``gate`` FMU with a Boolean output ``engaged``
enables contact (controlled impact); ``connections`` copy outputs to inputs after every step;
``held_slopes`` do so too and also pass the output's time derivative on as the input's
(a first-order hold: fmi2GetRealOutputDerivatives -> fmi2SetRealInputDerivatives); with
``breakpoints`` (an FMU with the output ``next_breakpoint``, s) no step crosses the next one,
so a piecewise-linear input passed on that way stays exact.

Every FMU steps exactly, so communication steps can be long. Between communication points
the gap g = z_upper - z_lower + rest_gap is searched for zeros: a sign change brackets one;
a touch-and-return inside a step is excluded with a bound on |g''|, else the step is halved
and searched again. The bound is the largest relative acceleration seen so far (a probe
step at the start, then every step), doubled: an estimate, as the master knows nothing of
the FMUs' equations. A zero is located by rollback (get/set FMU state) and safeguarded
Newton on g with the exact rate g', from the zero of the Hermite interpolant of g, g' at
both ends and at the last steps' starts in the same free flight (``_past``, where their
series converges), to far inside ``event_tolerance`` seconds. Steps that the bound keeps clear of contact share one
saved state (``_clear_step``): saving the FMUs' state costs about as much as a step. With
``Settings.output_derivatives`` (``simulation.predict_events``; off by default, slower with
cheap rollbacks), FMUs that give output derivatives (maxOutputDerivativeOrder >= 3) let the
master step to the gap's zero instead, from its Taylor series (``prediction``).

Impacts exchange the Newton restitution impulse through the FMUs' ``impulse`` inputs.
Chatter predicted to accumulate within ``chatter_time``, or an impact slower than
``stick_velocity``, ends in sticking: the force that keeps the gap closed over a step is
found from trial steps (g is affine in a held force), and the tips are released where that
force reaches zero. Modes: ``bounce``; ``controlled`` (contact only while the gate is
engaged); ``pluck`` (the lower tip passes the upper one, plucking it in its stroke
direction; contact re-arms when its stroke reverses: a sign change of its velocity across a
step is bisected to ``switch_tolerance``, and ends the step, so a reversal and the crossing
after it inside one step are both seen; two reversals inside one step, which take a step
longer than half the lower beam's period, are not).
"""
import math
import time as wallclock
from dataclasses import asdict, dataclass, field

from . import prediction
from .contact import accumulation_time, gap, restitution_impulse
from .search import EventSearch, stays_open
from .sticking import StickingSteps

_ACCEL_PROBE = 1e-4           # s: trial step that measures the free relative acceleration
_GRAZE_CLEARANCE = 1e-10      # m: after a grazing touch, contact returns beyond this gap
_ANCHOR_STEPS = 32            # steps taken from one saved state at most (the anchor)


@dataclass
class Settings:
    mode: str                   # bounce | controlled | pluck
    restitution: float
    rest_gap: float             # m: the lower tip sits this far below the upper at rest
    stick_velocity: float = 1e-6   # m/s
    chatter_time: float = 1e-5     # s: predicted accumulation sooner than this -> stick
    event_tolerance: float = 1e-12  # s
    switch_tolerance: float = 1e-9  # s: engagement switches (not impacts)
    max_step: float = 1e-3          # s
    gap_tolerance: float = 1e-12    # m: a gap this far below zero is a contact; closer to
                                    # zero is rounding (g is a difference of ~1e-3 m values)
    output_interval: float = 1e-3   # s
    output_derivatives: bool = False  # predict contacts from the FMUs' output derivatives
                                      # where both give them (``prediction``); off by default:
                                      # with cheap rollbacks the search is faster


@dataclass
class Stats:
    communication_steps: int = 0
    rollbacks: int = 0
    root_iterations: int = 0
    events: dict = field(default_factory=lambda: {"impact": 0, "pluck": 0, "stick": 0,
                                                  "release": 0, "grazing": 0,
                                                  "engage": 0, "disengage": 0,
                                                  "wrong_side_engage": 0,
                                                  "reversal": 0})
    wall_time_s: float = 0.0
    clear_steps: int = 0        # steps taken without their own saved state (clear of contact)
    replays: int = 0            # of those, re-run from their anchor: the bound did not hold
    predicted_steps: int = 0    # steps chosen by ``prediction``: from the gap's Taylor series,
                                # and the separation steps after its impacts


def _independent(links) -> bool:
    """Does no output of an FMU that ``links`` ((src, output, dst, input)) pass inputs to
    depend on those inputs (the dependencies its model structure declares)?"""
    return all(inp in dst.inert_inputs for _, _, dst, inp in links)


class Master(StickingSteps, EventSearch, prediction.PredictedSteps):
    """Couples ``lower`` and ``upper`` (FmuInstance) and records through ``recorder``."""

    def __init__(self, lower, upper, settings: Settings, recorder, gate=None,
                 connections=(), others=(), held_slopes=(), breakpoints=None):
        self.lower, self.upper, self.gate = lower, upper, gate
        self.s = settings
        self.recorder = recorder
        self.connections = list(connections)
        self.held_slopes = list(held_slopes)
        self.breakpoints = breakpoints
        self._segment_lengths = []  # s: step lengths recently taken (with breakpoints)
        self.instances = [lower, upper] + ([gate] if gate else []) + list(others)
        self.stats = Stats()
        self.stuck = False
        self.force = 0.0            # N: sticking force, compressive positive
        self.accel_bound = 0.0      # m/s^2: largest |g''| seen
        self.wrong_side = False     # controlled: engaged while the tips overlapped wrongly
        self.stroke = 1.0           # pluck: direction of the lower tip's stroke
        self.armed = True
        self.grazed = False         # just touched without approach speed and parted
        self.log: list[str] = []
        self._pending_rate = None   # g' after impulses that the next doStep applies
        self.pending_velocities = None  # (lower, upper) tip velocities after those impulses
        self._stick_limit = math.inf    # s: shorter stick steps while homing in on a release
        self._held_force = 0.0      # f_contact currently set in the FMUs
        self._gap_per_force = {}    # step length -> dg/dF of a force held over it
        self._anchor = None         # (saved state, [(start time, h)] of the clear steps since)
        self._tip_slots = lower.few("z", "zdot") + upper.few("z", "zdot")
        # the last move was a rollback or a search or trial point: ``_signed`` reads the tips
        # alone (at a communication point the rows and guards read the full batch anyway)
        self._searching = False
        self._signed_memo = (None, None, None, None, None)
        self._order = prediction.order_of(lower, upper) if settings.output_derivatives else 0
        self.derivative_bound = 0.0     # largest |g^(N)| seen (N = self._order)
        # (start, end, GapSeries): free flight known clear to end; a rollback keeps it (the
        # FMUs fly the same way again), impulses and a change of the held force end it
        self._window = None
        # without inputs passed between the FMUs, a series holds beyond the step it was read
        self._free_inputs = not (self.connections or self.held_slopes)
        # the inputs a search point's step passes on wait until the FMUs go on from there (a
        # rollback discards them), where no output read there depends on them. Outputs only:
        # output derivatives may depend on inputs, and are read (``prediction``) only at a
        # step's start, after the inputs were passed on
        self._lazy_inputs = not self._free_inputs and \
            _independent(self.connections + self.held_slopes)
        self._unpropagated = False
        # (t, g, g') at the starts of the last steps taken in free flight, no impulse, held
        # force or stroke change since (the search's first guess interpolates them too);
        # kept only where no input passed on goes to the tips' FMUs (their flight is smooth)
        self._past = ()
        self._smooth = not any(dst in (lower, upper) for _, _, dst, _ in
                               self.connections + self.held_slopes)
        self._propagate()
        if self.s.mode == "pluck":
            self.stroke = math.copysign(1.0, self.lower.get("zdot") or 1.0)
            self.armed = self.stroke * self.gap() > 0.0

    # --- plumbing --------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.lower.time

    def _propagate(self):
        for src, out, dst, inp in self.connections:
            dst.set(**{inp: src.get(out)})
        for src, out, dst, inp in self.held_slopes:
            dst.set(**{inp: src.get(out)})
            dst.set_derivative(inp, src.get_derivative(out))

    def _to_breakpoint(self, h: float) -> float:
        """h, shortened to end at the next breakpoint of the input if one is that close.

        With breakpoints, a length within 1e-9 (relative) of one taken before is snapped to it: the
        FMUs cache their exact propagator per step length, and BaseExcitation takes a time
        within 1e-7 of a sample interval from a sample as that sample.
        """
        if self.breakpoints is None:
            return h
        h, self._segment_lengths = to_breakpoint(
            h, self.breakpoints.get("next_breakpoint") - self.time, self._segment_lengths)
        return h

    def _settle(self):
        """Pass on the inputs a search point's step left waiting (``_lazy_inputs``)."""
        if self._unpropagated:
            self._unpropagated = False
            self._propagate()

    def _advance(self, h: float, force: float = 0.0, search: bool = False):
        """Step every FMU by h with ``force`` held, then pass the inputs on (at a point of
        an event ``search`` later, where allowed: ``_settle``)."""
        self._searching = False
        self._settle()
        self._pending_rate = self.pending_velocities = None
        if force != self._held_force:      # after a rollback the FMUs hold what was saved
            self._window = None
            self._past = ()
            self.lower.set(f_contact=-force)
            self.upper.set(f_contact=force)
            self._held_force = force
        for instance in self.instances:
            instance.step(h)
        if search and self._lazy_inputs:
            self._unpropagated = True
        elif not self._free_inputs:
            self._propagate()

    def _save(self):
        self._settle()          # a saved state holds its inputs
        return ([instance.get_state() for instance in self.instances], self._held_force,
                self._pending_rate, self.pending_velocities)

    def _restore(self, saved):
        states, self._held_force, self._pending_rate, self.pending_velocities = saved
        self._unpropagated = False      # the state restored holds its inputs
        for instance, state in zip(self.instances, states):
            instance.set_state(state)
        self.stats.rollbacks += 1

    def _free(self, saved):
        for instance, state in zip(self.instances, saved[0]):
            instance.free_state(state)

    def _go(self, saved, t0: float, h: float, force: float = 0.0):
        """Roll back to ``saved`` (taken at t0) and step by h: a point of an event search,
        where the master reads the tips alone (``_reads``)."""
        self._restore(saved)
        if h > 0.0:
            self._advance(h, force, search=True)
        self._searching = True

    def _reads(self):
        """The two FMUs' batched reads: at a communication point all outputs (the guards
        and the rows read them after the step: one getReal per FMU), inside an event
        search only the tips' z and zdot until a row needs more (``FmuInstance.read_few``)."""
        if self._searching:
            return self.lower.read_few(), self.upper.read_few()
        return self.lower.read(), self.upper.read()

    def _tips(self):
        """(z_lower, zdot_lower, z_upper, zdot_upper), from one batched read per FMU."""
        lower, upper = self._reads()
        lz, lv, uz, uv = self._tip_slots
        return lower[lz], lower[lv], upper[uz], upper[uv]

    def gap(self) -> float:
        """g = z_upper - z_lower + rest_gap (m), ``contact.gap``."""
        zl, _, zu, _ = self._tips()
        return gap(zl, zu, self.s.rest_gap)

    def _signed(self):
        """(g, g') in the direction of approach: g > 0 before a contact, < 0 past it;
        kept while the FMUs' batched reads (the same lists), the pending rate (the same
        object) and the stroke hold (the stroke changes in pluck mode alone)."""
        if self._searching:         # ``_reads``, written out: this is called every step
            lower, upper = self.lower.read_few(), self.upper.read_few()
        else:
            lower, upper = self.lower.read(), self.upper.read()
        pending, memo = self._pending_rate, self._signed_memo
        if memo[0] is lower and memo[1] is upper and memo[2] is pending \
                and memo[3] == self.stroke:
            return memo[4]
        sign = self._direction()
        lz, lv, uz, uv = self._tip_slots
        rate = pending if pending is not None else upper[uv] - lower[lv]
        signed = sign * gap(lower[lz], upper[uz], self.s.rest_gap), sign * rate
        self._signed_memo = (lower, upper, pending, self.stroke, signed)
        return signed

    def _direction(self) -> float:
        """The direction of approach: +1 (the lower tip strikes upward), or in pluck mode
        the lower tip's stroke (the sign of the signed gap and of the impact's speed)."""
        return self.stroke if self.s.mode == "pluck" else 1.0

    def _engaged(self) -> bool:
        return bool(self.gate.get("engaged")) if self.gate is not None else True

    def _contact_enabled(self) -> bool:
        if self.grazed:
            return False
        if self.s.mode == "pluck":
            return self.armed
        return self._engaged() and not self.wrong_side

    def _note(self, message: str):
        self.log.append(f"t={self.time:.12g} s: {message}")

    # --- main loop -------------------------------------------------------------------
    def run(self, stop_time: float, on_step=None, resume: bool = False):
        """Advance to ``stop_time``; ``on_step(time)`` is called after every step, when the
        master is between steps (a state ``get_state`` can save). ``resume``: continue a run
        whose state (FMUs and ``set_state``) was restored, without its first row and probe."""
        start = wallclock.perf_counter()
        if not resume:
            self._start_time, self._outputs = self.time, 1
            self.recorder.row(self, "output")
            self._probe_acceleration(min(self.s.max_step, self.s.output_interval) / 16)
        # the loop's constants, looked up once (a clear step costs a few microseconds); a
        # grid step within 1e-9 (relative) of a nominal length is snapped to it, so that
        # every regular step reuses one cached propagator and is exact for that length
        lower, stats, interval, max_step = self.lower, self.stats, self.s.output_interval, \
            self.s.max_step
        snap_step, snap_interval = 1e-9 * max_step, 1e-9 * interval
        target, stop = None, stop_time - 1e-13
        try:
            while lower.time < stop:
                if target is None:      # the next output time; a step ending this near is on it
                    target = min(self._start_time + self._outputs * interval, stop_time)
                    on_target = 1e-12 * max(1.0, target)
                h = target - lower.time
                if not h < max_step:    # min(max_step, h)
                    h = max_step
                if abs(h - max_step) <= snap_step:
                    h = max_step
                elif abs(h - interval) <= snap_interval:
                    h = interval
                if self.breakpoints is not None:
                    h = self._to_breakpoint(h)
                t_end = lower.time + h
                if self.stuck:
                    self._drop_anchor()
                    self._stick_step(h)
                elif not ((self._order and self._predicted_step(h)) or self._clear_step(h)):
                    self._drop_anchor()
                    self._free_step(h)
                self._settle()          # a step may end at a search point: inputs on
                stats.communication_steps += 1
                if lower.time == t_end and abs(t_end - target) <= on_target:
                    for instance in self.instances:   # onto the output grid, not a sum of
                        instance.time = target        # steps (the FMUs take t from here)
                    self.recorder.row(self, "output")
                    self._outputs += 1
                    target = None
                if on_step is not None:
                    on_step(lower.time)
        except BaseException:
            self._anchor = None    # freeing could fail too and hide why: freeInstance frees it
            raise
        finally:
            self._drop_anchor()
            self.stats.wall_time_s += wallclock.perf_counter() - start

    # --- checkpoints -----------------------------------------------------------------
    _STATE = ("stuck", "force", "accel_bound", "wrong_side", "stroke", "armed", "grazed",
              "log", "_pending_rate", "pending_velocities", "_stick_limit", "_held_force",
              "_start_time", "_outputs", "_segment_lengths", "derivative_bound", "_past")

    def get_state(self) -> dict:
        """The master's own state between steps, JSON-safe (the FMUs' states are theirs)."""
        state = {key: getattr(self, key) for key in self._STATE}
        state["gap_per_force"] = list(self._gap_per_force.items())
        state["stats"] = asdict(self.stats)
        state["window"] = self._window and [*self._window[:2], self._window[2].c]
        return state

    def set_state(self, state: dict):
        """Restore what ``get_state`` saved (FMU states are restored separately)."""
        for key in self._STATE:
            setattr(self, key, state[key])
        if self.pending_velocities is not None:
            self.pending_velocities = tuple(self.pending_velocities)
        self.log = list(self.log)
        self._past = tuple(tuple(point) for point in self._past)
        self._gap_per_force = {h: slope for h, slope in state["gap_per_force"]}
        self.stats = Stats(**state["stats"])
        window = state["window"]
        self._window = window and (window[0], window[1], prediction.GapSeries(window[2]))

    def _trial(self, h: float):
        """(g, g') now and after a free trial step of length h, which is rolled back."""
        t0, saved = self.time, self._save()
        g0, r0 = self._signed()
        self._advance(h)
        self._searching = True      # a trial point: the tips alone are read
        g1, r1 = self._signed()
        self._go(saved, t0, 0.0)
        self._free(saved)
        return g0, r0, g1, r1

    def _probe_acceleration(self, h: float):
        """Seed the bound on |g''| before the first step (it then grows with what the steps
        show)."""
        _, r0, _, r1 = self._trial(h)
        self.accel_bound = max(self.accel_bound, abs(r1 - r0) / h)

    # --- free flight -----------------------------------------------------------------
    def _clear_step(self, h: float) -> bool:
        """A free step that needs no state of its own to come back to: True when taken.

        Saving the FMUs' state before every step costs as much as the step. When the
        search's bound on |g''| keeps g > 0 over the whole step from its start,
        g(t0) + g'(t0) t - a t^2 / 2 > 0 on [0, h], the step needs no rollback unless it
        shows a larger |g''| (the search would then rule out a dip from the start alone),
        so up to ``_ANCHOR_STEPS`` such steps share the state saved before the first (the
        anchor; or a free step's, where it needed no event). The step's end is then judged
        exactly as ``_free_step`` judges it (a crossing, or a dip the updated bound
        allows); if it would search, the FMUs are re-run from the anchor to the step's
        start, the same steps bit for bit (each FMU is deterministic), and False lets the
        caller take the step with its own saved state. A run gives the same numbers either
        way. (A wider bound here would refuse steps that the search then takes without a
        probe, each with a saved state of its own.)
        """
        if self.gate is not None or self._pending_rate is not None \
                or (self.s.mode == "pluck" and not self.armed):
            return False
        t0, enabled = self.lower.time, self._contact_enabled()
        g0, r0 = self._signed()
        if enabled and not self._clear_by_bound(g0, r0, h):
            return False
        steps = self._anchored()
        self._advance(h)
        g1, r1 = self._signed()
        bound = self.accel_bound
        accel = abs(r1 - r0) / h
        if accel > bound:           # max(bound, accel) without the call, NaNs alike
            self.accel_bound = accel
        # what the search of a saved step would look at: a crossing, or a possible dip (with
        # the bound unchanged, ruled out by the check from the start above: its floor 0 is
        # above the search's, -gap_tolerance)
        if enabled and (g1 <= 0.0 or (accel > bound
                                      and self._dip_possible(g0, r0, g1, r1, h))):
            self.accel_bound = bound
            self._replay(t0)
            return False
        steps.append((t0, h))
        self._passed(t0, g0, r0)
        self.stats.clear_steps += 1
        if self.grazed or self.wrong_side:      # else ``_after_free_step`` has nothing to do
            self._after_free_step()
        return True

    def _anchored(self) -> list:
        """The anchor's list of steps taken since its saved state: a new anchor (the FMUs'
        state saved now) if there is none or it holds ``_ANCHOR_STEPS`` already. A step from
        here without a saved state of its own appends (start time, h): a replay re-runs it."""
        if self._anchor is None or len(self._anchor[1]) >= _ANCHOR_STEPS:
            self._drop_anchor()
            self._anchor = (self._save(), [])
        return self._anchor[1]

    def _curvature(self) -> float:
        """The search's bound on |g''| (m/s^2): twice the largest seen (and never zero)."""
        return 2.0 * self.accel_bound + 1e-9

    def _clear_by_bound(self, g0: float, r0: float, h: float) -> bool:
        """Does the search's bound on |g''| keep g > 0 over a step h from its start (a clear
        step)?"""
        return stays_open(g0, r0, h, self._curvature(), 0.0)

    def _replay(self, t0: float):
        """Back to t0 through the anchor: restore it and re-run the clear steps since."""
        saved, steps = self._anchor
        self._restore(saved)
        for start, h in steps:
            for instance in self.instances:
                instance.time = start
            self._advance(h)
        for instance in self.instances:
            instance.time = t0
        self.stats.replays += 1
        self._drop_anchor()

    def _drop_anchor(self):
        if self._anchor is not None:
            self._free(self._anchor[0])
            self._anchor = None

    def _free_step(self, h: float):
        t0 = self.time
        saved = self._save()
        enabled0, engaged0 = self._contact_enabled(), self._engaged()
        g0, r0 = self._signed()
        if enabled0 and g0 < -self.s.gap_tolerance and r0 < 0.0:
            self._free(saved)
            return self._impact()        # closing while already touching: impact now
        self._advance(h)
        g1, r1 = self._signed()
        self.accel_bound = max(self.accel_bound, abs(r1 - r0) / h)
        if self.s.mode == "pluck" and not self.armed and self._reversed():
            # disarmed: no contact can occur before the reversal, which ends the step
            self._bisect(saved, t0, h, self._reversed)
            self._free(saved)
            return self._rearm()
        if self.gate is not None and self._engaged() != engaged0:
            switch = self._locate_switch(saved, t0, h, engaged0)
            if enabled0:
                hit = self._search(saved, t0, t0, g0, r0, switch, *self._signed())
                if hit is not None:
                    self._free(saved)
                    return self._impact()
            self._free(saved)
            return self._on_switch(not engaged0)
        if enabled0:
            hit = self._search(saved, t0, t0, g0, r0, t0 + h, g1, r1, h)
            if hit is not None:
                self._free(saved)
                return self._impact()
        # the FMUs are where the step took them, bit for bit: its saved state anchors the
        # clear steps that follow (a replay re-runs it)
        self._anchor = (saved, [(t0, h)])
        self._passed(t0, g0, r0)
        self._after_free_step()

    def _passed(self, t0: float, g0: float, r0: float):
        """Keep (t0, g, g') of a free step taken from t0 (``_past``: the last two)."""
        if self._smooth:
            self._past = self._past[-1:] + ((t0, g0, r0),)

    def _after_free_step(self):
        if self.grazed:
            g, _ = self._signed()
            if g > _GRAZE_CLEARANCE or g < -_GRAZE_CLEARANCE:
                self.grazed = False     # opened (or closed for real: the next step impacts)
        if self.s.mode == "controlled" and self.wrong_side and self.gap() > 0.0:
            self.wrong_side = False
            self._note("tips back on the right side: contact enabled")

    def _reversed(self) -> bool:
        """Pluck: does the lower tip now move against the stroke it was disarmed in?"""
        return math.copysign(1.0, self.lower.get("zdot")) != self.stroke

    def _rearm(self):
        """At a stroke reversal: re-arm for the new direction if the lower tip is on the
        approach side for it; otherwise (it fell back without passing) wait for the next."""
        self.stroke = -self.stroke
        self._past = ()
        self.armed = self.stroke * self.gap() > 0.0
        self.stats.events["reversal"] += 1

    def _on_switch(self, engaged: bool):
        if engaged:
            self.stats.events["engage"] += 1
            if self.gap() < 0.0:
                self.wrong_side = True
                self.stats.events["wrong_side_engage"] += 1
                self._note("engaged while the tips overlap the wrong way: no impact; "
                           "contact waits until the gap opens")
        else:
            self.stats.events["disengage"] += 1
            self.wrong_side = False
            if self.stuck:
                self._release("disengaged")
        self.recorder.row(self, "engage" if engaged else "disengage")

    # --- impacts ---------------------------------------------------------------------
    def _impact(self):
        direction = self._direction()
        vd, md = self.lower.get("zdot", "m_eff")
        vp, mp = self.upper.get("zdot", "m_eff")
        u = direction * (vd - vp)
        if u <= 0.0:
            self.stats.events["grazing"] += 1
            if self.s.mode == "pluck":
                self._note("grazing crossing (no approach speed): no impulse")
                return
            if self._still_pressing():
                # the tips met without approach speed and press on: they move together
                self.stuck = True
                self.stats.events["stick"] += 1
                self.recorder.row(self, "stick")
            else:
                # touching at rounding level and parting: not a contact; ignore the gap
                # until it has opened (or truly closes)
                self.grazed = True
            return
        e = self.s.restitution
        stick = self.s.mode != "pluck" and (e * u < self.s.stick_velocity
                                            or self._chatter_predicted(u, e))
        outcome = restitution_impulse(vd, vp, md, mp, 0.0 if stick else e, direction)
        self._apply(outcome, md, mp)
        kind = "pluck" if self.s.mode == "pluck" else "impact"
        self.stats.events[kind] += 1
        self.recorder.impact(self, outcome)
        if self.s.mode == "pluck":
            self.armed = False
        if stick:
            self.stuck = True
            self.stats.events["stick"] += 1
            self.recorder.row(self, "stick")

    def _chatter_predicted(self, u: float, e: float) -> bool:
        """Would the impact sequence accumulate within ``chatter_time``?"""
        if e >= 1.0 or accumulation_time(e, u, -self._curvature()) \
                > self.s.chatter_time:
            return False    # even the largest pressing acceleration is too slow
        g0, r0, g1, _ = self._trial(_ACCEL_PROBE)
        accel = 2.0 * (g1 - g0 - r0 * _ACCEL_PROBE) / _ACCEL_PROBE**2
        return accumulation_time(e, u, accel) <= self.s.chatter_time

    def _apply(self, outcome, md: float, mp: float):
        """Set the impulses of ``outcome``; the FMUs apply them at their next doStep."""
        self.lower.set(impulse=md * (outcome.vd_after - outcome.vd_before))
        self.upper.set(impulse=mp * (outcome.vp_after - outcome.vp_before))
        self._pending_rate = outcome.vp_after - outcome.vd_after
        self._past = ()
        self._window = None
        self.pending_velocities = (outcome.vd_after, outcome.vp_after)

    def _release(self, why: str):
        self.stuck = False
        self._stick_limit = math.inf
        self.stats.events["release"] += 1
        self.recorder.row(self, "release")
        self.force = 0.0
        self._note(f"release: {why}")


def to_breakpoint(h: float, ahead: float, lengths: list) -> tuple[float, list]:
    """(step length, lengths): h (s) shortened to ``ahead`` (s from now to the input's next
    breakpoint) when that is closer, then snapped to a length of ``lengths`` (the last 16
    taken, newest first) within 1e-9 (relative) of it, and the lengths with it. The one
    rule of every loop stepping behind BaseExcitation (``Master``, ``studies.direct``)."""
    if 0.0 < ahead < h:
        h = ahead
    for length in lengths:
        if abs(h - length) <= 1e-9 * length:
            return length, lengths
    return h, [h] + lengths[:15]
