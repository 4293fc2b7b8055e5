"""Shared fixtures: the four FMUs, built once per test session into a temporary folder."""
import pytest

from orchestrator.build import build_all


@pytest.fixture(scope="session")
def fmu_paths(tmp_path_factory):
    """Model name -> path of a freshly built FMU."""
    return build_all(tmp_path_factory.mktemp("fmus"))
