"""Parameter checks shared by every physics constructor.

Each check raises ValueError naming the parameter and its allowed range, so that the
same message reaches a Python user, a config loader and an FMU log.
"""
import math


def positive(name: str, value: float) -> float:
    """Return ``value`` as float if it is finite and > 0, else raise ValueError."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be > 0 (allowed range (0, inf)), got {value!r}")
    return value


def finite(name: str, value: float) -> float:
    """Return ``value`` as float if it is finite, else raise ValueError."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value


def damping_ratio(name: str, value: float) -> float:
    """Return ``value`` if it lies in [0, 1) (under-damped or undamped), else raise."""
    value = float(value)
    if not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    return value


def non_negative(name: str, value: float) -> float:
    """Return ``value`` if it is finite and >= 0, else raise ValueError."""
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be >= 0 (allowed range [0, inf)), got {value!r}")
    return value
