"""Test-side view of a Result: its rows as dicts (the per-row checks read one row at a time)."""


def rows(result) -> list[dict]:
    """One dict per recorded row, {column: value}, from ``result.timeseries``."""
    series = result.timeseries
    names = list(series)
    return [{name: series[name][i].item() for name in names} for i in range(len(result.time))]
