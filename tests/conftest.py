"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
import piezofmu  # noqa: F401  (first: it limits BLAS threads before numpy loads)
import shutil

import pytest

from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.build import build_all
from piezofmu.packaging.cache import EXTRACTED


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Folder holding freshly built DrivingBeam.fmu, PiezoBimorph.fmu, ImpactController.fmu."""
    out = tmp_path_factory.mktemp("fmus")
    build_all(out)
    (out / EXTRACTED).mkdir()      # managed, as the cache is (PIEZOFMU_FMU_DIR makes it so)
    return out


@pytest.fixture
def own_fmu_dir(fmu_dir, tmp_path):
    """The session's FMUs copied as a user's own FMU folder (not one the cache manages:
    extracted per process, not persistently)."""
    folder = tmp_path / "own_fmus"
    folder.mkdir()
    for fmu in fmu_dir.glob("*.fmu"):
        shutil.copy2(fmu, folder / fmu.name)
    return folder


@pytest.fixture
def instantiate(fmu_dir):
    """instantiate(name, **parameters) -> FmuInstance through fmpy; closed after the test."""
    made = []

    def make(name, start_time=0.0, **parameters):
        instance = FmuInstance(fmu_dir / f"{name}.fmu", parameters=parameters,
                               start_time=start_time)
        made.append(instance)
        return instance

    yield make
    for instance in made:
        instance.close()


@pytest.fixture
def use_session_fmus(fmu_dir, monkeypatch):
    """The commands and runs use the session's FMUs instead of building into the user cache."""
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(fmu_dir))
