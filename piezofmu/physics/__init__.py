"""The physics of piezofmu, in one place: the FMUs bundle this package, and the
orchestrator and the analyses import it. Only numpy, scipy and relative imports, so that
``build_fmu.py`` can vendor it into an FMU under a unique name."""
from . import euler_bernoulli, excitation  # excitation: eagerly, see fmi/__init__.py
from .beams import BeamGeometry, BimorphGeometry, driving_beam, piezo_bimorph
from .checks import damping_ratio, finite, non_negative, positive
from .compliant_contact import (CompliantContact, ContactPoint, hunt_crossley_restitution,
                                hysteresis_factor)
from .controller import SliderCrank
from .exact import ExactLTI
from .load import HarmonicLoad
from .model import EULER_BERNOULLI, LUMPED, STRUCTURAL_MODELS, Electrical, StructuralModel
from .base_motion import ExternalBase, SineBase
from .subsystem import BeamSubsystem

__all__ = ["BeamGeometry", "BimorphGeometry", "BeamSubsystem", "Electrical", "ExactLTI",
           "ExternalBase", "SineBase", "HarmonicLoad",
           "SliderCrank", "StructuralModel", "CompliantContact", "ContactPoint",
           "hunt_crossley_restitution", "hysteresis_factor", "EULER_BERNOULLI", "LUMPED",
           "STRUCTURAL_MODELS",
           "driving_beam", "piezo_bimorph", "euler_bernoulli", "excitation", "damping_ratio",
           "finite",
           "non_negative", "positive"]
