"""The energy ledger of a run: the balance every beam FMU keeps, summed over the beams.

For each beam (``BeamSubsystem.quadratic_forms``), in the absolute frame:

    work_base + work_contact = (stored(t) - stored(0)) + energy_dissipated + energy_harvested

Summed over the two beams, ``work_contact`` is what the contact did on the pair: zero for
an elastic impact and a sticking force, negative (the restitution loss) for e < 1, never
positive: a contact cannot create energy. The balance holds only with the electrical
back-coupling on: without it the harvested energy is not drawn from the mechanics.
"""
from dataclasses import dataclass

#: relative imbalance above which a run's ledger counts as open (the FMUs step exactly:
#: closed runs measure 1e-12 to 1e-9, tests/test_orchestrator.py)
TOLERANCE = 1e-6


@dataclass(frozen=True)
class Ledger:
    """Totals of a run over every beam (J)."""

    work_base: float
    work_contact: float
    stored_change: float        # stored(t) - stored(0)
    dissipated: float
    harvested: float

    @property
    def scale(self) -> float:
        """The largest term (J): the imbalance is relative to it."""
        return max(abs(self.work_base), abs(self.work_contact), abs(self.stored_change),
                   abs(self.dissipated), abs(self.harvested))

    @property
    def residual(self) -> float:
        """Energy in minus energy accounted for (J); 0 for a closed ledger."""
        return (self.work_base + self.work_contact
                - (self.stored_change + self.dissipated + self.harvested))

    def relative(self, value: float) -> float:
        """``value`` relative to the scale (0 when every term is 0)."""
        return abs(value) / self.scale if self.scale > 0.0 else 0.0

    def closes(self, tolerance: float = TOLERANCE) -> bool:
        return self.relative(self.residual) <= tolerance

    def contact_creates_energy(self, tolerance: float = TOLERANCE) -> bool:
        return self.work_contact > 0.0 and self.relative(self.work_contact) > tolerance
