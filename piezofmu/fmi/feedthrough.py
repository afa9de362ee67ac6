"""Direct-feedthrough outputs computed when they are read, not at every fmi2SetXXX.

A host sets a slave's inputs before every doStep (libcosim: every connected input, every
step), and a direct-feedthrough slave's outputs must follow them. ``OutputsOnRead`` marks
the outputs stale at a set and publishes them at the next fmi2GetReal/fmi2GetBoolean,
fmi2GetFMUstate or fmi2SetFMUstate (``settle_outputs``: a saved state, and the values a
refused state falls back to, then hold the outputs of the inputs), so a set-step-read round
publishes once instead of twice. Mixed in before the slave base class; the slave calls
``mark_stale()`` where it would publish on a set and ``publish()`` sets ``stale = False``.
"""


class OutputsOnRead:
    """Mixin: ``stale`` outputs are published before they are read or saved."""

    stale = False

    def mark_stale(self):
        """Inputs were set: publish before the next read (only once there is a model); the
        shim serves no read until then."""
        self.stale = self.core.model is not None
        if self.stale:
            self.published.withhold()

    def lazy_outputs(self) -> tuple:
        return self.published.names if self.stale else ()

    def _settle(self):
        self.publish()
        self.share_outputs()      # the outputs of the inputs set, into the shim's table

    def get_real(self, vrs):
        if self.stale:
            self._settle()
        return super().get_real(vrs)

    def get_boolean(self, vrs):
        if self.stale:
            self._settle()
        return super().get_boolean(vrs)

    def settle_outputs(self):
        if self.stale:
            self._settle()
