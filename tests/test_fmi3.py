"""The FMI 3.0 builds (pythonfmu3): same equation files, valid, compliant, same trajectories."""
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from conftest import resolved_scenario, scenario
from orchestrator.registry import MODELS
from orchestrator.cosim.instance import FmuInstance

from test_fmu_standards import UNITLESS  # noqa: E402 - one list of the String and unitless variables


def fmu3(root, model):
    return root / "fmi3" / f"{model}.fmu"


@pytest.mark.parametrize("model", list(MODELS))
def test_fmi3_fmus_validate_and_are_compliant(fmu3_root, model):
    path = fmu3(fmu3_root, model)
    assert validate_fmu(str(path)) == []
    done = subprocess.run([shutil.which("fmutool"), "-input", str(path), "-check"], capture_output=True, text=True)
    assert "seems to be compliant with FMI-3.0" in done.stdout + done.stderr
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert root.get("fmiVersion") == "3.0"
    assert root.find("CoSimulation").get("canGetAndSetFMUState") == "true"
    defined = {u.get("name") for u in root.iter("Unit")}
    for v in root.find("ModelVariables"):
        assert v.get("description"), v.get("name")
        if v.get("name") not in UNITLESS:
            assert v.get("unit") in defined, v.get("name")


@pytest.mark.parametrize("model", list(MODELS))
def test_fmi3_and_fmi2_bundle_the_same_equation_files(fmu3_root, fmu_paths, model):
    def sources(path):
        with zipfile.ZipFile(path) as z:
            return {n.split("/", 2)[2]: z.read(n) for n in z.namelist() if n.startswith("resources/fc_")}

    two, three = sources(fmu_paths[model]), sources(fmu3(fmu3_root, model))
    assert set(two) == set(three)
    differing = {name for name in two if two[name] != three[name]}
    assert differing == {"fmi_backend.py"}  # only the runtime adapter differs, no equation is copied


@pytest.mark.parametrize("controller", ["SatPbc", "SatIntPbc", "PiPbc"])
def test_fmi3_reproduces_the_fmi2_trajectories(cosim, fmu3_root, controller):
    from orchestrator.cosim import master
    from orchestrator.cosim.system import open_system

    raw = scenario(controller, h_c=0.01, stop=2.0)
    two = cosim(raw)
    resolved = resolved_scenario(dict(raw, fmi_version=3))
    with open_system(resolved, fmu3_root) as system:
        assert system.plant.fmi3 and system.controller.fmi3
        three = master.run(system, resolved.scenario)
    assert list(two.table.columns) == list(three.table.columns)
    assert np.array_equal(two.table.to_numpy(), three.table.to_numpy())
    assert np.abs(two.table["plant.q_l2"]).max() > 0.1


def test_fmi3_state_restores_and_bad_parameters_are_named(fmu3_root):
    with FmuInstance(fmu3(fmu3_root, "SatIntPbc"), "c") as ctrl:
        ctrl.initialize({"observer_method": "euler"})
        ctrl.set(["q_l1", "q_m2"], [0.3, -0.2])
        ctrl.step(0.0, 0.01)
        saved, before = ctrl.get_state(), ctrl.get(["x_cl1", "sigma2", "i_m1"])
        ctrl.step(0.01, 0.01)
        assert ctrl.get(["x_cl1"]) != before[:1]
        ctrl.set_state(saved)
        assert ctrl.get(["x_cl1", "sigma2", "i_m1"]) == before
    with FmuInstance(fmu3(fmu3_root, "SatPbc"), "bad") as bad:
        with pytest.raises(Exception, match="initialisation failed: .*beta_l1 = 0.0 must be finite and > 0"):
            bad.initialize({"beta_l1": 0.0})
