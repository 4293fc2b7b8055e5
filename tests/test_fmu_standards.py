"""Each built FMU: fmpy validation, FMI compliance check, descriptions and units."""
import shutil
import subprocess
import zipfile
import xml.etree.ElementTree as ET

import pytest
from fmpy.validation import validate_fmu

from orchestrator.registry import MODELS

#: Variables whose quantity the paper gives no unit (see fmus/controller/sat_int_pbc.py), and the String
#: parameters.
UNITLESS = {"sigma1", "sigma2", "observer_method", "velocity_source"}


@pytest.mark.parametrize("model", list(MODELS))
def test_fmpy_validate_finds_no_problem(fmu_paths, model):
    assert validate_fmu(str(fmu_paths[model])) == []


@pytest.mark.parametrize("model", list(MODELS))
def test_fmutool_check_reports_compliance(fmu_paths, model):
    fmutool = shutil.which("fmutool")
    assert fmutool, "fmu-manipulation-toolbox is a test dependency"
    done = subprocess.run([fmutool, "-input", str(fmu_paths[model]), "-check"], capture_output=True, text=True)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "seems to be compliant with FMI-2.0" in output
    assert "No semantic error" in output


@pytest.mark.parametrize("model", list(MODELS))
def test_every_variable_has_a_description_and_a_defined_unit(fmu_paths, model):
    with zipfile.ZipFile(fmu_paths[model]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    defined = {u.get("name") for u in root.iter("Unit")}
    variables = root.find("ModelVariables")
    assert len(variables) > 0
    for v in variables:
        assert v.get("description"), v.get("name")
        real = v.find("Real")
        if v.get("name") not in UNITLESS:
            assert real is not None and real.get("unit") in defined, v.get("name")


def test_fmus_advertise_state_handling(fmu_paths):
    for path in fmu_paths.values():
        with zipfile.ZipFile(path) as z:
            cs = ET.fromstring(z.read("modelDescription.xml")).find("CoSimulation")
        assert cs.get("canGetAndSetFMUstate") == "true"
        assert cs.get("canSerializeFMUstate") == "true"
        assert cs.get("canHandleVariableCommunicationStepSize") == "true"
