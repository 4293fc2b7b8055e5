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


# --- complete model descriptions (both FMI versions) ---------------------------------------------------------

def _descriptions(fmu_paths, fmu3_root):
    """(FMI version, model, parsed modelDescription.xml) of every built FMU, FMI 2.0 and 3.0."""
    out = []
    for fmi, paths in ((2, fmu_paths), (3, {m: fmu3_root / "fmi3" / f"{m}.fmu" for m in MODELS})):
        for model, path in paths.items():
            with zipfile.ZipFile(path) as z:
                out.append((fmi, model, ET.fromstring(z.read("modelDescription.xml"))))
    return out


def test_the_default_experiment_is_the_papers(fmu_paths, fmu3_root):
    from fmus.numerics import Tolerances

    for fmi, model, root in _descriptions(fmu_paths, fmu3_root):
        experiment = root.find("DefaultExperiment")
        assert experiment is not None, (fmi, model)
        assert {k: float(v) for k, v in experiment.attrib.items()} == {
            "startTime": 0.0, "stopTime": 20.0, "stepSize": 0.001, "tolerance": Tolerances().rtol}, (fmi, model)


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_simulates_the_default_experiment(fmu_paths, fmu3_root, fmi):
    import fmpy

    path = fmu_paths["Encoder"] if fmi == 2 else fmu3_root / "fmi3" / "Encoder.fmu"
    assert fmpy.simulate_fmu(str(path))["time"][-1] == pytest.approx(20.0)


def test_every_unit_has_its_si_exponents(fmu_paths, fmu3_root):
    from fmus.units import BASE_UNITS

    for fmi, model, root in _descriptions(fmu_paths, fmu3_root):
        for unit in root.iter("Unit"):
            base = unit.findall("BaseUnit")
            assert len(base) == 1, (fmi, model, unit.get("name"))
            exponents = {k: int(v) for k, v in base[0].attrib.items()}
            assert exponents == BASE_UNITS[unit.get("name")], (fmi, model, unit.get("name"))
            assert exponents or unit.get("name") == "1", (fmi, model, unit.get("name"))  # no dimensionless by mistake
    assert BASE_UNITS["N.m.s/rad"] == {"kg": 1, "m": 2, "s": -1, "rad": -1}


def test_a_unit_without_exponents_is_refused():
    from fmus.units import UnknownUnitError, base_unit, unit_definitions

    with pytest.raises(UnknownUnitError, match="furlong"):
        unit_definitions(["rad", "furlong"])
    assert base_unit("1") == {} and base_unit("J") == {"kg": "1", "m": "2", "s": "-2"}


def test_min_is_declared_where_the_parameters_check_it(fmu_paths, fmu3_root):
    """A parameter declares min="0" exactly where its dataclass refuses a negative value (the FMI ``min`` is
    inclusive: for a strict > 0 check it is the bound, and 0 itself stays refused by the model)."""
    import dataclasses
    import math

    from fmus.parameters import ParameterError

    classes = set(_parameter_classes())
    minimum = {}
    for cls in classes:
        for f in dataclasses.fields(cls):
            if isinstance(f.default, str):
                continue
            try:
                cls(**{f.name: math.nextafter(0.0, -1.0)})
                refused = False
            except ParameterError as error:
                refused = f.name in error.names
            assert (f.metadata.get("minimum") == 0.0) == refused, (cls.__name__, f.name)
            minimum[f.name] = f.metadata.get("minimum")
    assert minimum["k_s1"] == 0.0 and minimum["F_s1"] == 0.0 and minimum["v_s1"] is None
    for fmi, model, root in _descriptions(fmu_paths, fmu3_root):
        for v in root.find("ModelVariables"):
            node = v.find("Real") if fmi == 2 else v
            if node is None or v.get("causality") != "parameter":
                continue
            expected = minimum.get(v.get("name"))
            assert node.get("min") == (None if expected is None else "0.0"), (fmi, model, v.get("name"))


#: The modules whose dataclasses hold the FMUs' parameters.
PARAMETER_MODULES = ("fmus.plant.flexjoint", "fmus.sensor.encoder", "fmus.numerics", "fmus.controller.interface",
                     "fmus.controller.pi_pbc", "fmus.controller.sat_pbc", "fmus.controller.sat_int_pbc")


def _parameter_classes():
    import dataclasses
    import importlib

    for name in PARAMETER_MODULES:
        module = importlib.import_module(name)
        for value in vars(module).values():
            if isinstance(value, type) and dataclasses.is_dataclass(value) and value.__module__ == name:
                yield value


def test_version_and_guid_come_from_the_build(fmu_paths, fmu3_root):
    from orchestrator import __version__
    from orchestrator.fmu.build import guid
    from orchestrator.fmu.bundle import built_digest

    for fmi, model, root in _descriptions(fmu_paths, fmu3_root):
        path = fmu_paths[model] if fmi == 2 else fmu3_root / "fmi3" / f"{model}.fmu"
        assert root.get("version") == __version__
        assert root.get("guid" if fmi == 2 else "instantiationToken") == guid(built_digest(path))
        assert root.get("generationDateAndTime") is None


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_instantiates_with_the_guid(fmu_paths, fmu3_root, fmi):
    import fmpy

    path = fmu_paths["PiPbc"] if fmi == 2 else fmu3_root / "fmi3" / "PiPbc.fmu"
    result = fmpy.simulate_fmu(str(path), stop_time=0.01)
    assert result["time"][-1] == pytest.approx(0.01)


def test_a_rebuild_of_unchanged_sources_is_byte_identical(tmp_path):
    from orchestrator.fmu.build import build_all

    first = build_all(tmp_path / "a", models=["Encoder"])["Encoder"].read_bytes()
    again = build_all(tmp_path / "b", models=["Encoder"], force=True)["Encoder"].read_bytes()
    assert first == again
