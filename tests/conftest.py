"""Shared fixtures: the FMUs, built once per test session into a temporary folder."""
import pytest

from orchestrator.cosim.instance import FmuInstance
from orchestrator.fmu.build import build_all


@pytest.fixture(scope="session")
def fmu_paths(tmp_path_factory):
    """Model name -> path of a freshly built FMU."""
    return build_all(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def fmu_dir(fmu_paths):
    """The folder of the session's FMUs."""
    return next(iter(fmu_paths.values())).parent


@pytest.fixture(scope="session")
def cosim(fmu_dir):
    """Run a scenario dict through the master: ``cosim(raw) -> Results``."""
    from orchestrator.cosim import master
    from orchestrator.cosim.system import open_system

    def run(raw):
        resolved = resolved_scenario(raw)
        with open_system(resolved, fmu_dir) as system:
            return master.run(system, resolved.scenario)

    return run


def resolved_scenario(raw, source="test.toml"):
    """A raw scenario dict, validated and resolved."""
    from orchestrator.cosim.resolve import resolve
    from orchestrator.cosim.scenario import validate

    return resolve(validate(raw, source))


def scenario(controller="SatPbc", h_c=0.001, h_p=0.001, stop=1.0, params=None, **master):
    """A raw scenario dict for the tests."""
    return {"name": "t", "stop_time": stop, "plant": {"fmu": "FlexJointPlant", "step": h_p},
            "controller": {"fmu": controller, "step": h_c, "parameters": dict(params or {})}, "master": master}


@pytest.fixture
def open_fmu(fmu_paths):
    """``open_fmu(model, name=None, parameters=None, path=None)``: an initialised instance, closed after the test."""
    opened = []

    def _open(model, name=None, parameters=None, path=None):
        inst = FmuInstance(path or fmu_paths[model], name or f"{model}{len(opened)}")
        opened.append(inst)
        inst.initialize(parameters)
        return inst

    yield _open
    for inst in opened:
        inst.close()


@pytest.fixture(scope="session")
def fmu3_root(tmp_path_factory):
    """A --fmus folder whose fmi3/ holds freshly built FMI 3.0 FMUs."""
    root = tmp_path_factory.mktemp("fmus_root")
    build_all(root / "fmi3", fmi=3)
    return root


@pytest.fixture(scope="session")
def c_fmus(tmp_path_factory):
    """Model name -> path of the tests' C FMUs (:mod:`c_fmus`), compiled once per session."""
    import shutil

    import c_fmus

    if shutil.which("gcc") is None or not (c_fmus.headers_dir() / "fmi3Functions.h").is_file():
        pytest.skip("needs gcc and the FMI headers that fmpy ships")
    return c_fmus.build_all(tmp_path_factory.mktemp("c_fmus"))
