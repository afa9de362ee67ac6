"""Test-side reading of the CLI's stderr: the one line a failure must print."""

PREFIX = "piezofmu: error: "


def error_line(capsys) -> str:
    """The single stderr line of a failed command, without its ``piezofmu: error:`` prefix."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(PREFIX), err
    return err[0][len(PREFIX):]
