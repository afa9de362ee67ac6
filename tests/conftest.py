"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
import piezofmu  # noqa: F401  (first: it limits BLAS threads before numpy loads)
import pytest

from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.build import build_all


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Folder holding freshly built DrivingBeam.fmu, PiezoBimorph.fmu, ImpactController.fmu."""
    out = tmp_path_factory.mktemp("fmus")
    build_all(out)
    return out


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
