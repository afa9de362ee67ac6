"""The README and docs describe the repository as it is: the layout table names every
room and nothing that is not there; the docs' relative links resolve."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def layout_rows() -> dict:
    table = README.split("## Layout", 1)[1].split("\n\n## ", 1)[0]
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| `([^`]+)` \| (.+) \|$", table, re.M)}


def test_layout_lists_every_room_and_only_rooms_that_exist():
    rows = layout_rows()
    assert all((ROOT / path).exists() for path in rows), [p for p in rows if not (ROOT / p).exists()]
    packages = {f"piezofmu/{p.name}/" for p in (ROOT / "piezofmu").iterdir()
                if (p / "__init__.py").is_file()}
    assert packages <= set(rows)
    for path, what in rows.items():          # files a row names inside its folder exist
        if path.endswith("/"):
            for name in re.findall(r"`([\w/]+\.py)`", what):
                assert (ROOT / path / name).is_file(), f"{path}{name}"


def test_run_room_lists_its_modules():
    named = set(re.findall(r"`(\w+\.py)`", layout_rows()["piezofmu/run/"]))
    present = {p.name for p in (ROOT / "piezofmu" / "run").glob("*.py")} - {"__init__.py"}
    assert named == present


def test_relative_links_in_the_docs_resolve():
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", page.read_text()):
            assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_paths_named_in_the_docs_exist():
    """`piezofmu/...`, `examples/...`, `tests/...`, `docs/...`, `benchmarks/...` in
    backticks (a ``::test`` suffix and a trailing ``/`` allowed)."""
    pattern = r"`((?:piezofmu|examples|tests|docs|benchmarks|fmu_sources)/[\w./-]*?)(?:::\w+)?`"
    missing = [(page.name, path) for page in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
               for path in re.findall(pattern, page.read_text()) if not (ROOT / path).exists()]
    assert missing == []
