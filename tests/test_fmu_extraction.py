"""The persistent FMU extraction of a cache folder (cosim.library, packaging.cache): one
folder per FMU file content, made atomically by whichever process comes first, reused by
the others unmodified, and removed once its FMU file is no longer in the folder."""
import errno
import io
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from piezofmu.packaging import cache
from piezofmu.packaging.cache import EXTRACTED, ensure_fmus, persistent_extraction

ROOT = Path(__file__).resolve().parents[1]
_EXTRACT = ("import sys; from pathlib import Path\n"
            "from piezofmu.cosim.library import _unzipped\n"
            "print(_unzipped(Path(sys.argv[1])))\n")


def _managed_copy(fmu_dir: Path, folder: Path, name: str = "PiezoBimorph") -> Path:
    """A folder the cache manages (it has .extracted/) holding one built FMU."""
    _copy_fmu(fmu_dir, folder, name)
    return folder / f"{name}.fmu"


def _copy_fmu(fmu_dir: Path, folder: Path, name: str):
    """One built FMU into a folder the cache manages (made with .extracted/ if new)."""
    (folder / EXTRACTED).mkdir(parents=True, exist_ok=True)
    shutil.copy2(fmu_dir / f"{name}.fmu", folder / f"{name}.fmu")


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.stat().st_size)
            for p in sorted(folder.rglob("*"))}


def test_concurrent_processes_extract_once_and_share_the_folder(tmp_path, fmu_dir):
    fmu = _managed_copy(fmu_dir, tmp_path / "fmus")
    env = dict(os.environ, TMPDIR=str(tmp_path))
    runs = [subprocess.Popen([sys.executable, "-c", _EXTRACT, str(fmu)], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for _ in range(4)]
    outcomes = [run.communicate(timeout=120) + (run.returncode,) for run in runs]
    assert all(code == 0 for _, _, code in outcomes), outcomes
    final = persistent_extraction(fmu)
    assert {out.strip() for out, _, _ in outcomes} == {str(final)}
    # the one folder of this content, whole, nothing unfinished left; no temporary copy
    assert [p.name for p in (fmu.parent / EXTRACTED).iterdir()] == [final.name]
    assert final.name.startswith("PiezoBimorph-") and len(final.name) == len("PiezoBimorph-") + 16
    assert (final / "modelDescription.xml").is_file()
    sources = list((final / "resources").rglob("*.py"))
    assert sources and all(
        (s.parent / "__pycache__" / f"{s.stem}.{sys.implementation.cache_tag}.pyc").is_file()
        for s in sources)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fmus"]


def test_a_run_reuses_the_extraction_without_modifying_it(tmp_path, fmu_dir):
    fmu = _managed_copy(fmu_dir, tmp_path / "fmus")
    first = subprocess.run([sys.executable, "-c", _EXTRACT, str(fmu)], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
    assert first.returncode == 0, first.stderr
    final = Path(first.stdout.strip())
    before = _tree(final)
    simulate = ("from piezofmu.cosim.instance import FmuInstance\n"
                f"FmuInstance({str(fmu)!r}, 'p', {{'resistance': 1.0e5}}).close()\n"
                "from piezofmu.cosim.library import _unzipped\n"
                f"print(_unzipped(__import__('pathlib').Path({str(fmu)!r})))\n")
    again = subprocess.run([sys.executable, "-c", simulate], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip() == str(final) and _tree(final) == before


def test_a_new_build_removes_the_extractions_of_files_no_longer_there(tmp_path):
    built = ensure_fmus(tmp_path)
    root = built / EXTRACTED
    assert root.is_dir()
    current = persistent_extraction(built / "PiezoBimorph.fmu")
    current.mkdir()
    old = root / "PiezoBimorph-0123456789abcdef"          # an earlier build's content
    dead = root / f"{cache.PART_PREFIX}999999999-x"       # a killed process's unfinished one
    live = root / f"{cache.PART_PREFIX}{os.getpid()}-x"   # one being made right now
    for folder in (old, dead, live):
        folder.mkdir()
    assert ensure_fmus(tmp_path) == built                  # nothing built: nothing removed
    assert old.is_dir() and dead.is_dir()
    path = built / "DrivingBeam.fmu"
    path.write_bytes(path.read_bytes()[:1000])             # broken: the next call rebuilds
    ensure_fmus(tmp_path)
    assert sorted(p.name for p in root.iterdir()) == sorted([current.name, live.name])


def test_an_fmu_outside_a_managed_folder_is_extracted_per_process(tmp_path, own_fmu_dir):
    (tmp_path / "tmp").mkdir()
    own = own_fmu_dir / "PiezoBimorph.fmu"
    assert persistent_extraction(own) is None
    run = subprocess.run([sys.executable, "-c", _EXTRACT, str(own)],
                         cwd=ROOT, env=dict(os.environ, TMPDIR=str(tmp_path / "tmp")),
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert Path(run.stdout.strip()).parent == tmp_path / "tmp"
    assert list((tmp_path / "tmp").iterdir()) == [] and not (own.parent / EXTRACTED).exists()


def test_a_read_only_cache_falls_back_to_a_per_process_extraction(tmp_path, fmu_dir,
                                                                  monkeypatch):
    """Root ignores file modes, so the refused write is a PermissionError raised for it."""
    from piezofmu.cosim import library
    fmu = _managed_copy(fmu_dir, tmp_path / "fmus")
    real = library.tempfile.mkdtemp

    def refused_in_the_cache(prefix=None, dir=None):
        if dir is not None:
            raise PermissionError(13, "Permission denied", dir)
        return real(prefix=prefix, dir=str(tmp_path / "tmp"))

    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(library.tempfile, "mkdtemp", refused_in_the_cache)
    folder = Path(library._unzipped(fmu))
    assert folder.parent == tmp_path / "tmp" and (folder / "modelDescription.xml").is_file()
    assert list((fmu.parent / EXTRACTED).iterdir()) == []
    # removed at this process's exit (not now: the session's FMUs may be extracted here too)
    assert str(folder) in library._temporary


def test_an_fmu_in_a_managed_folder_given_by_a_relative_path_instantiates(tmp_path, fmu_dir):
    """``--fmu-dir relfmus`` (or a relative XDG_CACHE_HOME): the extraction fmpy loads from
    is absolute (fmpy makes a file URI of it), and the FMU steps as from its absolute path."""
    _managed_copy(fmu_dir, tmp_path / "fmus")
    script = ("from piezofmu.cosim.instance import FmuInstance\n"
              "values = []\n"
              "for path in ('fmus/PiezoBimorph.fmu', %r):\n"
              "    fmu = FmuInstance(path, 'p', {'resistance': 1.0e5, 'z_start': 1e-4})\n"
              "    fmu.step(1e-3)\n"
              "    values.append(fmu.get('z', 'voltage'))\n"
              "    fmu.close()\n"
              "assert values[0] == values[1], values\n" % str(tmp_path / "fmus" / "PiezoBimorph.fmu"))
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr


def _variant(source: Path, tag: str) -> bytes:
    """The FMU's bytes with its model description tagged ``tag``: every tag gives the same
    size (the description is stored uncompressed, the tag padded to the text it replaces)."""
    text = b"Piezoelectric bimorph"
    out = io.BytesIO()
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(text, f"variant {tag}".encode().ljust(len(text)))
                info.compress_type = zipfile.ZIP_STORED
            dst.writestr(info, data)
    return out.getvalue()


def _rewrite_in_place(path: Path, content: bytes, mtime_ns: int):
    """New content into the same inode, its mtime set back (a copy keeping times does so)."""
    with open(path, "r+b") as handle:
        handle.write(content)
        handle.truncate()
    os.utime(path, ns=(mtime_ns, mtime_ns))


@pytest.mark.parametrize("managed", [True, False], ids=["managed", "own folder"])
def test_an_fmu_rewritten_in_place_with_its_times_kept_is_a_new_version(tmp_path, fmu_dir,
                                                                        monkeypatch, managed):
    """In one process, an FMU file rewritten in place with the same size and inode, its
    mtime set back with os.utime: its check, its extraction and its model description are
    those of the new content (the caches key a file version by ctime too). Every version
    counts as settled at once, so the caches keep what they found."""
    from piezofmu.cosim import library
    monkeypatch.setattr("piezofmu.packaging.versions.SETTLED_S", -1.0)
    folder = tmp_path / "fmus"
    (folder / EXTRACTED).mkdir(parents=True) if managed else folder.mkdir()
    fmu, old = folder / "PiezoBimorph.fmu", time.time_ns() - 3600 * 10**9
    first, second = (_variant(fmu_dir / "PiezoBimorph.fmu", tag) for tag in "AB")
    fmu.write_bytes(first)
    os.utime(fmu, ns=(old, old))
    before = os.stat(fmu)
    assert cache.fmu_is_usable(fmu)
    assert library._description(fmu)[0].description.startswith("variant A")
    extraction = Path(library._unzipped(fmu)) / "modelDescription.xml"
    assert b"variant A" in extraction.read_bytes()

    _rewrite_in_place(fmu, second, old)
    after = os.stat(fmu)
    assert (after.st_ino, after.st_size, after.st_mtime_ns) == \
        (before.st_ino, before.st_size, before.st_mtime_ns)
    assert library._description(fmu)[0].description.startswith("variant B")
    extraction = Path(library._unzipped(fmu)) / "modelDescription.xml"
    assert b"variant B" in extraction.read_bytes()

    broken = bytearray(second)      # a byte of the bundled library: its CRC fails
    broken[len(second) // 3] ^= 0xFF
    _rewrite_in_place(fmu, bytes(broken), old)
    assert not cache.fmu_is_usable(fmu)


_HOLD = ("import sys, time\nfrom pathlib import Path\nfrom piezofmu.packaging import cache\n"
         "cache._hold(Path(sys.argv[1]))\nprint('held', flush=True)\ntime.sleep(300)\n")


def test_a_build_removes_the_superseded_cache_folders_that_nobody_uses(tmp_path, fmu_dir,
                                                                         monkeypatch):
    """A build into the cache (sources of a new hash) removes the folders of older builds
    and what a killed removal left, but not a folder that a running process holds (it uses
    those FMUs), nor the folder this process holds (ensure_fmus took it)."""
    monkeypatch.delenv("PIEZOFMU_FMU_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(cache.fmu_build, "build_one",       # a build in a blink: a copy
                        lambda name, out: shutil.copy2(fmu_dir / f"{name}.fmu",
                                                       Path(out) / f"{name}.fmu"))
    root = tmp_path / "piezofmu" / "fmus"
    unused, used = root / "0123456789ab", root / "ba9876543210"
    leftover, other = root / ".removing-1-abcdefabcdef", root / "not-a-build"
    never_held = root / "aaaabbbbcccc"      # used only by versions before the locks: kept
    for folder in (unused, used, leftover, other, never_held):
        _managed_copy(fmu_dir, folder)
    for folder in (unused, used):
        (folder / cache.IN_USE).touch()     # held once, by a process that has ended
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(used)], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        current = ensure_fmus()
        assert current == root / cache.fmu_build.source_hash()
        assert sorted(p.name for p in root.iterdir()) == sorted([current.name, used.name,
                                                                 other.name, never_held.name])
        assert (used / "PiezoBimorph.fmu").is_file()
        remover = subprocess.run([sys.executable, "-c", "import sys\nfrom pathlib import Path"
                                  "\nfrom piezofmu.packaging import cache\n"
                                  "cache._remove_unused(Path(sys.argv[1]))", str(current)],
                                 cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert remover.returncode == 0, remover.stderr
        assert not _missing_any(current)        # held here: not removed
    finally:
        holder.kill()
        holder.wait()
    cache._remove_superseded(current)           # its holder has ended: removed now
    assert sorted(p.name for p in root.iterdir()) == sorted([current.name, other.name,
                                                             never_held.name])


_USE_BY_PATH = ("import sys, time\nfrom piezofmu.packaging.cache import ensure_fmus\n"
                "ensure_fmus(sys.argv[1])\nprint('using', flush=True)\ntime.sleep(300)\n")


def test_a_cache_folder_used_by_its_path_is_held(tmp_path, fmu_dir, monkeypatch):
    """A process that uses a folder of the cache by its path (a sweep's worker, a Dask
    worker on the same host: ``ensure_fmus(<the cache folder>)``) holds it, so that a build
    of other sources does not remove the FMUs under it."""
    monkeypatch.delenv("PIEZOFMU_FMU_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    root = tmp_path / "piezofmu" / "fmus"
    used = root / "0123456789ab"
    for name in cache.fmu_build.FMUS:
        _copy_fmu(fmu_dir, used, name)
    (used / cache.IN_USE).touch()
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    worker = subprocess.Popen([sys.executable, "-c", _USE_BY_PATH, str(used)], cwd=ROOT,
                              env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert worker.stdout.readline() == "using\n"
        current = root / "fedcba987654"
        current.mkdir()
        cache._remove_superseded(current)
        assert not _missing_any(used)
    finally:
        worker.kill()
        worker.wait()
    cache._remove_superseded(current)
    assert not used.exists()


def test_a_read_only_cache_is_used_as_it_is(tmp_path, fmu_dir, monkeypatch):
    """A cache on a read-only mount (its lock files cannot be opened: EROFS, not a
    permission error) is used, not refused: ``ensure_fmus`` returns it, whole."""
    monkeypatch.delenv("PIEZOFMU_FMU_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = cache.fmu_cache_dir()
    for name in cache.fmu_build.FMUS:
        _copy_fmu(fmu_dir, folder, name)

    def read_only(path, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(path))
    monkeypatch.setattr(cache, "open", read_only, raising=False)
    monkeypatch.setattr(cache, "_held", {})
    assert cache.ensure_fmus() == folder


def _missing_any(folder: Path) -> bool:
    return not all((folder / f"{name}.fmu").is_file() for name in cache.fmu_build.FMUS)


def test_a_just_written_fmu_is_read_and_hashed_once_per_check(tmp_path, fmu_dir, monkeypatch):
    """An FMU file changed in the last SETTLED_S seconds (its digest is not kept): a check
    reads and hashes it once, the bytes it tests being those it hashed; a broken one fails."""
    import hashlib
    import types
    from piezofmu.packaging import versions
    hashed = []

    def sha256(data):
        hashed.append(len(data))
        return hashlib.sha256(data)
    monkeypatch.setattr(versions, "hashlib", types.SimpleNamespace(sha256=sha256))
    monkeypatch.setattr(cache, "_verified", set())
    fmu = _managed_copy(fmu_dir, tmp_path / "fmus")
    assert not versions.settled(versions.file_version(fmu))
    assert cache.fmu_is_usable(fmu)
    assert hashed == [fmu.stat().st_size]
    broken = bytearray(fmu.read_bytes())
    broken[len(broken) // 3] ^= 0xFF
    fmu.write_bytes(bytes(broken))
    hashed.clear()
    assert not cache.fmu_is_usable(fmu)
    assert hashed == [len(broken)]


def test_the_folder_of_piezofmu_fmu_dir_is_not_held(tmp_path, fmu_dir, monkeypatch):
    """$PIEZOFMU_FMU_DIR outside the per-source-hash cache: no build removes it, so a
    process that uses it takes no in-use lock there (nothing would ever test it)."""
    folder = tmp_path / "fmus"
    for name in cache.fmu_build.FMUS:
        _copy_fmu(fmu_dir, folder, name)
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(folder))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(cache, "_held", {})
    assert ensure_fmus() == folder
    assert not (folder / cache.IN_USE).exists() and cache._held == {folder: None}
    inside = cache._cache_root() / "0123456789ab"   # in the cache: removable, so held
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(inside))
    for name in cache.fmu_build.FMUS:
        _copy_fmu(fmu_dir, inside, name)
    assert ensure_fmus() == inside and cache._held[inside] is not None
