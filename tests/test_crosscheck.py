"""Cross-check bundles: fmpy simulates each FMU from _in.csv and _ref.opt and validates against _ref.csv."""
import pytest
from fmpy import simulate_fmu
from fmpy.util import read_csv, read_ref_opt_file, validate_result

from orchestrator.interop import crosscheck
from orchestrator.registry import MODELS


@pytest.fixture(scope="module")
def bundles(tmp_path_factory, fmu_dir):
    return crosscheck.write(tmp_path_factory.mktemp("crosscheck"), fmu_dir)


@pytest.mark.parametrize("model", list(MODELS))
def test_bundle_validates_with_fmpy(bundles, model):
    folder = bundles[model]
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [f"{model}.fmu", f"{model}_in.csv", f"{model}_ref.csv", f"{model}_ref.opt", "README.md"])
    opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    reference = read_csv(str(folder / f"{model}_ref.csv"))
    result = simulate_fmu(str(folder / f"{model}.fmu"), start_time=opts["StartTime"], stop_time=opts["StopTime"],
                          output_interval=opts["StepSize"], relative_tolerance=opts["RelTol"],
                          input=read_csv(str(folder / f"{model}_in.csv")), fmi_type="CoSimulation")
    assert validate_result(result, reference, stop_time=opts["StopTime"]) == 0
    assert set(reference.dtype.names) <= set(result.dtype.names)
    moving = [n for n in reference.dtype.names[1:] if abs(reference[n]).max() > 1e-3]
    assert len(moving) >= 3  # the reference is not a flat line
