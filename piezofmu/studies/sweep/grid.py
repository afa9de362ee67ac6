"""The sweep grid: axes of config keys and their values, and the points they span."""
import itertools
import math

from ...run.config import SCHEMA, ConfigError


def _plain(value):
    """numpy scalars to Python ones (repr of np.float64 is not a plain number)."""
    return value.item() if hasattr(value, "item") and not isinstance(value, (str, bytes)) \
        else value


def _fmt(value) -> str:
    """The one text form of a value in the results file (floats by repr: exact)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _check_key(key, what="sweep axis"):
    if not isinstance(key, str) or "." not in key:
        raise ConfigError(f"{what} must be a dotted config key section.key, got {key!r}")
    section, _, name = key.partition(".")
    if section not in SCHEMA or name not in SCHEMA[section]:
        raise ConfigError(f"unknown key {key}")


def normalize_axes(axes) -> list[tuple[str, list]]:
    """Check the axes (keys known, values given, no repeats) and return plain lists."""
    out, seen = [], set()
    if not axes:
        raise ConfigError("a sweep needs at least one axis")
    for axis in axes:
        try:
            key, values = axis
        except (TypeError, ValueError):
            raise ConfigError(f"a sweep axis is (key, values), got {axis!r}") from None
        _check_key(key)
        if key in seen:
            raise ConfigError(f"{key} is swept twice")
        seen.add(key)
        values = [_plain(v) for v in values]
        if not values:
            raise ConfigError(f"{key}: no values to sweep")
        texts = [_fmt(v) for v in values]
        if len(set(texts)) != len(texts):
            raise ConfigError(f"{key}: repeated values in the sweep")
        out.append((key, values))
    return out


def grid_points(axes) -> list[dict]:
    """The points of the grid, in index order (first axis outermost)."""
    keys = [key for key, _ in axes]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in axes))]


def axis_values(start, stop, points, log=False, key="axis") -> list[float]:
    """``points`` values from ``start`` to ``stop`` (both included), linear or geometric."""
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ConfigError(f"{key}: the number of points must be an integer >= 1, got {points!r}")
    try:
        start, stop = float(start), float(stop)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: the range must be numbers, got {start!r} to {stop!r}") \
            from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ConfigError(f"{key}: the range must be finite, got {start!r} to {stop!r}")
    if points == 1:
        if start != stop:
            raise ConfigError(f"{key}: one point needs --from equal to --to "
                              f"(got {start!r} to {stop!r})")
        return [start]
    if start == stop:
        raise ConfigError(f"{key}: empty range {start!r} to {stop!r} for {points} points")
    if log:
        if start <= 0 or stop <= 0:
            raise ConfigError(f"{key}: a log range needs positive ends, got {start!r} to "
                              f"{stop!r}")
        a, b = math.log(start), math.log(stop)
        values = [math.exp(a + (b - a) * i / (points - 1)) for i in range(points)]
    else:
        values = [start + (stop - start) * i / (points - 1) for i in range(points)]
    values[0], values[-1] = start, stop
    return values
