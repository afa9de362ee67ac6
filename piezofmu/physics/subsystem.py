"""A beam subsystem as it runs inside an FMU: state, exact step, impulse, energy ledger.

The FMU sources wrap this class; the analysis code uses the same class (or its matrices),
so there is one implementation of the equations (see ``model.py`` for their form).

State vector x = [q, q', v] (v = 0 and unused for a beam without electrics). The augmented
state used for stepping is y = [q, q', v, F, *generator] with the base generator of
``base_motion``: [s, c] = Q [sin, cos](Omega t) for the internal sine, or [zb, zb', a, j] for
a base that follows an input acceleration (held or first-order hold over the step).

The energy ledger is lazy: a step of a length whose energy integrals have not been made
yet computes y(t + h) = Phi(h) y only and keeps (y, h) as its pending integrals; they are
added to the ledger when it is read (``ledger``), at an impulse or the next step, and to
the copy ``get_state`` makes, always by the same products in the same order, so the ledger's bits do not
depend on when it is read. A step of a new length rolled back unread (event location tries
many lengths) never makes its Gram matrices; a repeated length adds its integrals at once.
"""

from operator import add

import numpy as np

from . import checks
from .exact import ExactLTI
from .model import StructuralModel
from .terms import compile_sums

Q_, QD, V, F = range(4)
BASE = 4                         # first generator state
LEDGER = ("energy_harvested", "energy_dissipated", "work_base", "work_contact")


class BeamSubsystem:
    """One beam (optionally with its RC load) under base motion.

    Parameters: ``model`` (StructuralModel) and ``base``, a generator of ``base_motion``:
    ``SineBase`` for the internal sine zb = Q sin(2 pi f t), ``ExternalBase`` for a base
    that follows the input a_base. Positions and velocities in the public API are
    absolute tip values (m, m/s).
    """

    def __init__(self, model: StructuralModel, base):
        self.model = model
        self.base = base
        self.size = BASE + self.base.size
        self.lti = ExactLTI(self.state_matrix(), self.quadratic_forms())
        m, el = model, model.electrical
        # the coefficients of the hot paths (``outputs``, ``kinematics``), in their formulas' order
        self._tip = (m.tip_gain, float(m.base_excited))
        self._energy = (0.5 * m.rigid_mass, m.base_inertia, 0.5 * m.mass_q,
                        0.5 * m.stiffness_q, 0.5 * el.capacitance if el else None)
        self._resistance = el.resistance if el else None
        self._outputs = compile_sums(self.size + 2, *self.output_sums())
        self.time = 0.0
        # y at the end of the last step: x = y[:3] is the state. A step writes F and the
        # generator into it, or into a copy where a snapshot holds it (``_shared``).
        self._y = np.zeros(self.size)
        self._shared = False
        # the ledger as Python floats: the totals of the forms (``ledger_totals``), which
        # steps replace, and of the LEDGER names without a form (a beam without electrics:
        # energy_harvested), which no step changes
        forms = self.lti.form_names
        self._unformed = tuple(name for name in LEDGER if name not in forms)
        self._totals, self._fixed = [0.0] * len(forms), (0.0,) * len(self._unformed)
        self._pending = None       # (y, h) of the last step, its integrals not yet added

    @property
    def x(self) -> np.ndarray:
        """The state [q, q', v] (a read-only view)."""
        x = self._y[:3]
        x.flags.writeable = False
        return x

    @x.setter
    def x(self, value):
        self._y = self._y.copy()      # earlier views of x keep their values
        self._y[:3] = value
        self._shared = False

    def state_values(self) -> list:
        """[q, q', v] as Python floats (a key of the state, cheaper than ``x``)."""
        return self._y[:3].tolist()

    @property
    def ledger(self) -> dict:
        """{name: J} since the start (in LEDGER order), the last step's integrals included
        (a new dict: later steps do not change it)."""
        return self._ledger_of(self.ledger_totals(), self._fixed)

    @ledger.setter
    def ledger(self, value: dict):
        self._totals = [float(value[name]) for name in self.lti.form_names]
        self._fixed = tuple(float(value[name]) for name in self._unformed)
        self._pending = None

    def ledger_totals(self) -> list:
        """The ledger's entries of the forms, in ``lti.form_names`` order (energy_dissipated,
        work_base, work_contact and, with electrics, energy_harvested), the last step's
        integrals included: for a caller that reads them at once (an FMU's publish), the
        list that later steps and impulses change."""
        if self._pending is not None:
            self._settle()
        return self._totals

    def _ledger_of(self, totals, fixed) -> dict:
        """{name: J} in LEDGER order of the forms' ``totals`` and the ``fixed`` rest."""
        found = dict(zip(self.lti.form_names + self._unformed, (*totals, *fixed)))
        return {name: found[name] for name in LEDGER}

    def _with_pending(self, totals: list, pending) -> list:
        """``totals`` plus the integrals of the ``pending`` step (y, h), added in the order
        of the forms, as a step adds them."""
        return list(map(add, totals, self.lti.integrals(*pending).tolist()))

    @property
    def integrals_pending(self) -> bool:
        """True if the last step's energy integrals are not in the ledger yet (a length
        whose Gram matrices have not been made: reading ``ledger`` makes them)."""
        return self._pending is not None

    def _settle(self):
        """Add the pending step's integrals to the ledger."""
        self._totals = self._with_pending(self._totals, self._pending)
        self._pending = None

    # --- equations -------------------------------------------------------------------
    @property
    def amplitude(self) -> float:
        """Q (m) of the internal sine (0 for an external base)."""
        return getattr(self.base, "amplitude", 0.0)

    @property
    def omega(self) -> float:
        """Omega (rad/s) of the internal sine (0 for an external base)."""
        return getattr(self.base, "omega", 0.0)

    def base_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Base displacement, velocity and acceleration as rows over y."""
        rows = []
        for local in self.base.rows():
            row = np.zeros(self.size)
            row[BASE:] = local
            rows.append(row)
        return tuple(rows)

    def state_matrix(self) -> np.ndarray:
        """Augmented matrix M of y' = M y (the equations of ``model.py``)."""
        m, be, el = self.model, float(self.model.base_excited), self.model.electrical
        a = np.zeros((self.size, self.size))
        a[Q_, QD] = 1.0
        a[QD, Q_] = -m.stiffness_q / m.mass_q
        a[QD, QD] = -m.damping_q / m.mass_q
        a[QD, F] = m.tip_gain / m.mass_q
        a[QD] -= be * m.base_inertia / m.mass_q * self.base_rows()[2]     # -I_q zb''
        if el is not None:
            if el.backward_coupling:
                a[QD, V] = -el.theta / m.mass_q
            a[V, QD] = el.theta / el.capacitance
            a[V, V] = -1.0 / (el.resistance * el.capacitance)
        a[BASE:, BASE:] = self.base.block()
        return a

    def tip_position_row(self) -> np.ndarray:
        """z = be zb + T q, as a row over y."""
        row = float(self.model.base_excited) * self.base_rows()[0]
        row[Q_] = self.model.tip_gain
        return row

    def tip_velocity_row(self) -> np.ndarray:
        """z' = be zb' + T q', as a row over y."""
        row = float(self.model.base_excited) * self.base_rows()[1]
        row[QD] = self.model.tip_gain
        return row

    def quadratic_forms(self) -> dict:
        """Integrands of the energy ledger as symmetric matrices over y.

        Energy balance (absolute frame): work_base + work_contact
        = stored(t) - stored(0) + energy_dissipated + energy_harvested, with
        base power zb' (M_rigid zb'' + I_q q'' - F) (the root force times base velocity).
        """
        m, el = self.model, self.model.electrical
        be = float(m.base_excited)

        def sym(u, v):
            return 0.5 * (np.outer(u, v) + np.outer(v, u))

        e = np.eye(self.size)
        _, velocity, acceleration = self.base_rows()
        qdd = self.state_matrix()[QD]
        base_force = m.rigid_mass * acceleration + m.base_inertia * qdd - e[F]
        forms = {
            "energy_dissipated": m.damping_q * np.outer(e[QD], e[QD]),
            "work_base": be * sym(velocity, base_force),
            "work_contact": sym(e[F], self.tip_velocity_row()),
        }
        if el is not None:
            forms["energy_harvested"] = np.outer(e[V], e[V]) / el.resistance
        return forms

    # --- state -----------------------------------------------------------------------
    def augmented(self, force: float = 0.0) -> np.ndarray:
        """y at the current time with tip force ``force`` (N) (a new array)."""
        y = self._y.copy()
        y[F] = force
        self.base.write_generator(y, BASE, self.time)
        return y

    def tip_derivatives(self, order: int, force: float = 0.0, base_input=None) -> np.ndarray:
        """z^(1), ..., z^(order) of the absolute tip position now (m/s, m/s^2, ...), exact:
        z^(k) = (tip_position_row M^k) . y, y' = M y, with the tip force ``force`` (N) and,
        for an external base, ``base_input`` = (a_base (m/s^2), its slope (m/s^3)) as they
        will be held over the next step. zdot's k-th derivative is z^(k + 1)."""
        rows = getattr(self, "_derivative_rows", None)
        if rows is None or len(rows) < order:
            row, matrix, stacked = self.tip_position_row(), self.state_matrix(), []
            for _ in range(order):
                row = row @ matrix
                stacked.append(row)
            rows = self._derivative_rows = np.array(stacked)
        y = self.augmented(force)
        if base_input is not None and self.base.external:
            y[BASE + 2], y[BASE + 3] = base_input
        with np.errstate(over="ignore", invalid="ignore"):   # a diverged state: the master
            return rows[:order] @ y                           # sees inf/NaN and says so

    def base_motion(self) -> tuple[float, float]:
        """(zb (m), zb' (m/s)) at the current time."""
        return self.base.motion(self.time)

    def set_base_input(self, acceleration: float, slope: float = 0.0):
        """External base: a_base (m/s^2) at the start of the next step and its slope (m/s^3)."""
        self.base.set_input(acceleration, slope)

    def set_initial(self, time: float, z: float, zdot: float, voltage: float = 0.0):
        """Set the state from the absolute tip position z (m), velocity (m/s) and voltage (V)."""
        self.time = checks.finite("start time", time)
        self.base.start(self.time)
        zb, zbd = self.base_motion()
        be = float(self.model.base_excited)
        t = self.model.tip_gain
        v = checks.finite("initial voltage", voltage) if self.model.electrical else 0.0
        self.x = np.array([(checks.finite("initial z", z) - be * zb) / t,
                           (checks.finite("initial zdot", zdot) - be * zbd) / t, v])
        self.ledger = dict.fromkeys(LEDGER, 0.0)
        self.initial_stored = self.stored_energy()

    @property
    def z(self) -> float:
        """Absolute tip position (m): ``tip_position_row`` over y, in scalars (hot path)."""
        zb, _ = self.base.motion(self.time)
        return self.model.tip_gain * float(self._y[Q_]) + float(self.model.base_excited) * zb

    @property
    def zdot(self) -> float:
        """Absolute tip velocity (m/s): ``tip_velocity_row`` over y, in scalars."""
        _, zbd = self.base.motion(self.time)
        return self.model.tip_gain * float(self._y[QD]) + float(self.model.base_excited) * zbd

    def kinematics(self) -> tuple:
        """(z (m), zdot (m/s), zb (m), zb' (m/s), stored energy (J)) now, from one
        evaluation of the base motion. Stored energy: kinetic (absolute frame) + strain
        + electric."""
        return self.outputs()[:5]

    def outputs(self) -> tuple:
        """``kinematics`` and the voltage (V) and power (W): what an FMU publishes after a
        step, from one evaluation of the base motion and one read of the state (the sums of
        ``output_sums``, compiled once per model)."""
        zb, zbd = self.base.motion(self.time)
        return self._outputs(*self._y.tolist(), zb, zbd)

    def output_sums(self) -> tuple:
        """The one home of the outputs' operations (``terms``' module doc): (the sums over
        w = [y (size), zb, zb', the sums...], the w index of each of ``outputs``' values).
        The status shim's armed step evaluates them too (``fmi/beam_slave.py``)."""
        n = self.size
        t, be = self._tip
        half_rigid, inertia, half_mass, half_stiffness, half_capacitance = self._energy
        zb, zbd, clamp, stored, z, zdot, power = range(n, n + 7)
        nothing = (3, 0, 0, 0.0)
        sums = [
            [(0, zbd, 0, be)],                                 # the clamp's velocity
            # stored: kinetic (absolute frame) + strain + electric
            [(1, clamp, clamp, half_rigid), (1, clamp, QD, inertia), (1, QD, QD, half_mass),
             (1, Q_, Q_, half_stiffness),
             (1, V, V, half_capacitance) if half_capacitance is not None else nothing],
            [(0, Q_, 0, t), (0, zb, 0, be)],                   # z
            [(0, QD, 0, t), (0, clamp, 0, 1.0)],               # zdot
            [(2, V, V, self._resistance) if self._resistance else nothing],   # power
        ]
        return sums, (z, zdot, zb, zbd, stored, V, power)

    def armed_values(self) -> tuple:
        """(y, time, ``ledger_totals``) for the shim's armed step."""
        return self._y, self.time, self.ledger_totals()

    def resume(self, y, time: float, totals):
        """Take back the state the shim's armed steps reached (``armed_values``' form)."""
        self._y, self._shared, self.time = np.array(y), False, time
        self._totals = list(totals)

    @property
    def voltage(self) -> float:
        """Voltage across the load (V); 0 for a beam without electrics."""
        return self.outputs()[5]

    @property
    def power(self) -> float:
        """Instantaneous harvested power v^2 / R (W)."""
        return self.outputs()[6]

    def stored_energy(self) -> float:
        """Kinetic + strain + electric energy (J), kinetic energy in the absolute frame."""
        return self.kinematics()[4]

    # --- dynamics --------------------------------------------------------------------
    def apply_impulse(self, impulse: float):
        """Change the tip velocity by impulse / m_eff (impulse in N s) at the current time."""
        if impulse == 0.0:
            return
        if self._pending is not None:
            self._settle()                         # the impulse comes after the last step
        m, totals, forms = self.model, self._totals, self.lti.form_names
        before = self.zdot
        y = self._y = self._y.copy()       # a snapshot or a view of x may hold the old one
        self._shared = False
        y[QD] += m.tip_gain * impulse / m.mass_q
        totals[forms.index("work_contact")] += impulse * 0.5 * (before + self.zdot)
        # The root force zb'(M zb'' + I_q q'' - F) has an impulsive part too: q' jumps by
        # T J / m_q, so the clamp transmits (I_q T / m_q - 1) J while moving at zb'. Zero
        # for a point mass on a spring (I_q = m_q, T = 1: base_correction off), mu - 1 for
        # the corrected lumped model, I_1 Phi(L) - 1 ~ 0.57 for the modal one.
        if m.base_excited:
            _, zbd = self.base_motion()
            totals[forms.index("work_base")] += zbd * impulse * (
                m.base_inertia * m.tip_gain / m.mass_q - 1.0)

    def step(self, h: float, force: float = 0.0) -> bool:
        """Advance exactly by h (s) with the tip force ``force`` (N) held over the step.
        Returns ``integrals_pending`` (True: a length whose integrals wait)."""
        if self._pending is not None:
            self._settle()
        y = self._y.copy() if self._shared else self._y   # x = y[:3] is not written
        y[F] = force
        base, lti = self.base, self.lti
        base.write_generator(y, BASE, self.time)
        y1, increments = lti.advance_lazily(y, h)
        self._y, self._shared = y1, False
        base.advance(y1, BASE)
        self.time += h
        if increments is None:
            self._pending = (y, h)
            return True
        self._totals = list(map(add, self._totals, increments))
        return False

    # --- saved states ------------------------------------------------------------------
    def snapshot(self) -> tuple:
        """Everything that evolves, as an immutable value (references to arrays that are
        not written again: the next step copies y): what ``restore`` takes back, in this
        process."""
        self._shared = True
        return (self.time, self._y, (tuple(self._totals), self._fixed), self._pending,
                self.initial_stored, self.base.snapshot())

    def restore(self, snapshot: tuple):
        """Take back a ``snapshot`` of this subsystem (or of one with the same model)."""
        self.time, self._y, (totals, self._fixed), self._pending, self.initial_stored, base = \
            snapshot
        self._shared = True
        self._totals = list(totals)
        self.base.restore(base)

    def state_of(self, snapshot: tuple) -> dict:
        """The JSON form of a ``snapshot`` (Python floats, its pending integrals added):
        ``get_state`` of the subsystem as it was."""
        time, y, (totals, fixed), pending, initial_stored, base = snapshot
        if pending is not None:
            totals = self._with_pending(totals, pending)
        return {"time": float(time), "x": y[:3].tolist(), "ledger": self._ledger_of(totals, fixed),
                "initial_stored": float(initial_stored), "base": self.base.state_of(base)}

    def get_state(self) -> dict:
        """Everything that evolves, as JSON-safe Python floats (for FMU state handling)."""
        return self.state_of(self.snapshot())

    def set_state(self, state: dict):
        """Restore a state made by ``get_state`` (copies, never references)."""
        self.time = float(state["time"])
        self.x = np.array(state["x"], dtype=float)
        self.ledger = state["ledger"]
        self.initial_stored = float(state["initial_stored"])
        self.base.set_state(state.get("base", {}))
