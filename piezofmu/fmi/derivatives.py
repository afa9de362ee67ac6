"""fmi2SetRealInputDerivatives and fmi2GetRealOutputDerivatives for pythonfmu slaves.

pythonfmu 0.7 answers both with "FMI function not supported". The FMU's binary shim
(``fmu_sources/shim``) implements them by forwarding to the inner fmi2SetReal / fmi2GetReal
with the value reference encoded as ``vr + order * DERIVATIVE_VR_STRIDE`` (order 1..14;
15 stands for any order outside that range). The mixin below decodes those references in
``set_real`` / ``get_real``, which pythonfmu calls for every fmi2SetReal / fmi2GetReal, and
never raises: an input without derivatives, an order other than 1 or a value that is not
finite is logged with status error (the call is refused, nothing changes), which the shim
turns into fmi2Error.

Input derivatives are kept in the slave's values as ``der(<input>)`` (so that they are
part of the FMU state) and apply to the next doStep only: the slave resets them after it.
"""
import math

from .slave_support import ERROR, INITIALIZATION, INSTANTIATED, STEPPING, TERMINATED, FmiSlave

DERIVATIVE_VR_STRIDE = 1 << 28      # must equal DERIVATIVE_VR_STRIDE in status_shim.c
_UINT32 = (1 << 32) - 1             # pythonfmu passes references as C ints: from order 8 on
                                    # the encoded reference arrives negative
_INVALID_ORDER = 15


def derivative_key(name: str) -> str:
    return f"der({name})"


class DerivativeChannel:
    """Mixin for an Fmi2Slave with a ``core`` (SlaveCore).

    ``INTERPOLATED``: names of Real inputs that accept a first derivative. Subclasses that
    give output derivatives override ``output_derivative(name, order)`` (or, to compute
    the derivatives of one call together, ``output_derivatives(asked)``).
    """

    INTERPOLATED = ()

    def declare_input_derivatives(self):
        """Give every interpolated input its derivative value 0 (held), so that the set of
        values, and thus of the FMU state, is the same before and after one is set."""
        self._plans = {}       # batch of value references -> its plan (``_plan``)
        for name in self.INTERPOLATED:
            self.core.values[derivative_key(name)] = 0.0

    def take_input(self, name: str) -> tuple:
        """(value, first derivative) of the interpolated input ``name`` for the doStep
        that runs now; the derivative is reset to 0 (held): it applies to this step only."""
        v, key = self.core.values, derivative_key(name)
        slope, v[key] = float(v[key]), 0.0
        return float(v[name]), slope

    _PLANS = 64         # batches of value references with a kept plan (``_plan``)

    def _plan(self, vrs):
        """(indices of the plain references, [(index, reference, order, name or None)] of
        the encoded ones) of a batch, kept per batch (a master asks for the same
        derivatives at every communication point)."""
        plans = self._plans
        key = tuple(vrs)
        plan = plans.get(key)
        if plan is None:
            plain, encoded = [], []
            for index, vr in enumerate(key):
                if 0 <= vr < DERIVATIVE_VR_STRIDE:
                    plain.append(index)
                    continue
                vr = int(vr) & _UINT32
                order, target = divmod(vr, DERIVATIVE_VR_STRIDE)
                var = self.core.declared.get(target)
                encoded.append((index, vr, order, var.name if var is not None else None))
            plan = (plain, encoded)
            if len(plans) < self._PLANS:
                plans[key] = plan
        return plan

    def set_real(self, vrs, values):
        if not vrs or (max(vrs) < DERIVATIVE_VR_STRIDE and min(vrs) >= 0):   # no derivatives
            return super().set_real(vrs, values)
        plain, encoded = self._plan(vrs)
        if not self._allowed("fmi2SetRealInputDerivatives", INSTANTIATED, INITIALIZATION,
                             STEPPING):
            return None
        if plain:
            super().set_real([vrs[i] for i in plain], [values[i] for i in plain])
        for i, _, order, name in encoded:
            value = float(values[i])
            if name not in self.INTERPOLATED:
                accepted = ", ".join(self.INTERPOLATED) or "none"
                self.core.reject(f"fmi2SetRealInputDerivatives: {self._label(vrs[i], name)} "
                               f"takes no derivatives (inputs that do: {accepted})")
            elif order != 1:
                self.core.reject(f"fmi2SetRealInputDerivatives: {name}: only order 1 is "
                               f"supported, got order {self._order(order)}")
            elif not math.isfinite(value):
                self.core.reject(f"fmi2SetRealInputDerivatives: {name}: derivative must be "
                               f"finite, got {value!r}")
            else:
                self.core.values[derivative_key(name)] = value

    def get_real(self, vrs, *args):
        found = self._read("Real", vrs)                    # the fast path: plain values
        return found if found is not None else self._get_real_or_derivatives(vrs, *args)

    def _get_real_or_derivatives(self, vrs, *args):
        """fmi2GetReal past the fast path: output derivatives, or what is wrong."""
        plain, encoded = self._plan(vrs)
        if not encoded:
            return super().get_real(vrs, *args)            # logs what is wrong
        if not self._allowed("fmi2GetRealOutputDerivatives", STEPPING, TERMINATED, ERROR):
            return [0.0] * len(vrs)
        out = [0.0] * len(vrs)
        if plain:
            for i, value in zip(plain, super().get_real([vrs[i] for i in plain], *args)):
                out[i] = value
        asked = [(name, order) for _, _, order, name in encoded]
        for (i, vr, order, name), value in zip(encoded, self.output_derivatives(asked)):
            if value is None:
                self.core.reject(f"fmi2GetRealOutputDerivatives: no derivative of order "
                               f"{self._order(order)} for {self._label(vr, name)}")
                value = 0.0
            out[i] = float(value)
        return out

    @staticmethod
    def _label(vr, name):
        return name if name is not None else f"value reference {vr % DERIVATIVE_VR_STRIDE}"

    @staticmethod
    def _order(order):
        return "out of 1..14" if order == _INVALID_ORDER else str(order)

    def output_derivative(self, name: str, order: int):
        """The order-th time derivative of output ``name`` now, or None if not given."""
        return None

    def output_derivatives(self, asked) -> list:
        """The derivatives of ``asked``, (output name or None, order) pairs, in one call
        (each a value or None); slaves that compute them together override this."""
        return [self.output_derivative(name, order) if name is not None else None
                for name, order in asked]


class InterpolatingSlave(DerivativeChannel, FmiSlave):
    """An FmiSlave with the derivative channel."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_derivatives()
