"""Parameter resolution: typed values with the FMUs' own defaults, and one table of bad inputs
rejected the same way by every command that reads a scenario."""
import re
import shutil
from pathlib import Path

import pytest

from conftest import resolved_scenario, scenario
from fmus.controller import sat_pbc
from fmus.controller.interface import ObserverOptions
from fmus.numerics import Tolerances
from fmus.plant import flexjoint
from orchestrator import cli, registry
from orchestrator.cosim.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[1]


def test_resolution_types_values_and_fills_the_fmus_defaults():
    resolved = resolved_scenario(scenario(params={"alpha_l1": 1, "observer_method": "euler", "max_step": 2e-3}))
    assert resolved.controller.values == {"alpha_l1": 1.0, "observer_method": "euler", "max_step": 2e-3}
    assert type(resolved.controller.values["alpha_l1"]) is float
    assert resolved.law is sat_pbc and resolved.law_parameters == sat_pbc.Parameters(alpha_l1=1.0)
    assert resolved.observer == ObserverOptions("euler", 2e-3)
    assert resolved.plant_parameters == flexjoint.PlantParameters()
    assert resolved.plant.get(Tolerances) == Tolerances() and resolved.plant.values == {}
    assert resolved.set_point == [-1.0, 1.0]
    assert resolved.saturation_bounds == [1.0 + 0.4, 0.8 + 0.4]


def test_every_registered_model_resolves_with_its_defaults():
    for model in registry.MODELS.values():
        raw = scenario(model.name if model.kind == "controller" else "SatPbc")
        resolved = resolved_scenario(raw)
        assert resolved.controller.model.kind == "controller" and resolved.plant.model.kind == "plant"
        assert set(resolved.controller.groups) == set(resolved.controller.model.parameter_classes)


def test_a_stateless_controller_has_no_observer_options():
    resolved = resolved_scenario(scenario("PiPbc"))
    assert resolved.observer is None and resolved.controller.model.stateless
    with pytest.raises(ScenarioError, match="PiPbc \\(controller\\) has no parameter 'observer_method'"):
        resolved_scenario(scenario("PiPbc", params={"observer_method": "rk4"}))


def test_a_foreign_fmu_keeps_its_values_for_the_model_description_check():
    raw = scenario(params={"anything": 3})
    raw["controller"]["fmu"] = "other/Controller.fmu"
    resolved = resolved_scenario(raw)
    assert resolved.controller.model is None and resolved.controller.values == {"anything": 3}
    assert resolved.law is None and resolved.set_point is None and resolved.observer is None


def test_all_problems_are_listed_together():
    raw = scenario(params={"K_c1": -1.0, "alpha_11": 0.5})
    raw["plant"]["parameters"] = {"D_m1": -1.0}
    with pytest.raises(ScenarioError) as caught:
        resolved_scenario(raw)
    keys = [re.match(r"test\.toml: (\S+):", p).group(1) for p in caught.value.problems]
    assert sorted(keys) == ["controller.parameters.K_c1", "controller.parameters.alpha_11", "plant.parameters.D_m1"]


# (scenario, --set, what the message must say: key, component and reason)
BAD = [
    ("paper_c1", "controller.parameters.alpha_11=0.5",
     "controller.parameters.alpha_11: SatPbc (controller) has no parameter 'alpha_11'; did you mean alpha_m1, alpha_l1"),
    ("paper_c1", "controller.parameters.K_c1=-1",
     "controller.parameters.K_c1: SatPbc (controller): K_c1 = -1.0 must be finite and > 0"),
    ("pi_pbc", "controller.parameters.K_I1=-3",
     "controller.parameters.K_I1: PiPbc (controller): K_I1 = -3.0 must be finite and > 0"),
    ("paper_c1", "plant.parameters.a1=0.01",
     "plant.parameters.a1: FlexJointPlant (plant): a1*a2 = 0.00073 must exceed b^2 = 0.007396"),
    ("paper_c1", "plant.parameters.D_m1=-1",
     "plant.parameters.D_m1: FlexJointPlant (plant): D_m1 = -1.0 must be finite and > 0"),
    ("paper_c1", "plant.parameters.rtol=0",
     "plant.parameters.rtol: FlexJointPlant (plant): rtol = 0.0 must be finite and > 0"),
    ("paper_c1", "controller.parameters.observer_method=Euler",
     "controller.parameters.observer_method: SatPbc (controller): observer_method = 'Euler' must be 'rk4' or 'euler'"),
    ("paper_c1", "controller.parameters.observer_method=eular",
     "controller.parameters.observer_method: SatPbc (controller): observer_method = 'eular' must be 'rk4' or 'euler'"),
    ("paper_c1", "controller.parameters.max_step=-1",
     "controller.parameters.max_step: SatPbc (controller): max_step = -1.0 must be finite and > 0"),
    ("paper_c1", "controller.parameters.alpha_l1='big'",
     "controller.parameters.alpha_l1: SatPbc (controller): alpha_l1 is Real, got str 'big'"),
    ("paper_c1", "controller.fmu=SatPBC",
     "controller.fmu: unknown model 'SatPBC'; use one of PiPbc, SatPbc, SatIntPbc or a path to a .fmu file"),
]
COMMANDS = ["run", "sweep", "analyze", "export", "paper"]


def _paper_scenarios(tmp_path, name, assignment):
    """A copy of scenarios/ in which ``name``.toml carries the bad assignment (paper takes no --set)."""
    folder = tmp_path / "scenarios"
    shutil.copytree(ROOT / "scenarios", folder)
    key, _, value = assignment.partition("=")
    table, _, leaf = key.rpartition(".")
    path = folder / f"{name}.toml"
    text = path.read_text()
    if "'" in value:
        value = value.replace("'", '"')
    elif not re.fullmatch(r"[-+0-9.eE]+", value):
        value = f'"{value}"'
    lines = text.splitlines()
    if f"[{table}]" not in lines:
        lines.append(f"[{table}]")
    start = lines.index(f"[{table}]") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("[")), len(lines))
    lines[start:end] = [f"{leaf} = {value}"] + [line for line in lines[start:end] if not line.startswith(f"{leaf} =")]
    path.write_text("\n".join(lines) + "\n")
    return folder, path


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("name, assignment, message", BAD, ids=[b[1] for b in BAD])
def test_every_command_rejects_bad_parameters_alike(tmp_path, capsys, fmu_dir, command, name, assignment, message):
    out = tmp_path / "out"
    source = ROOT / "scenarios" / f"{name}.toml"
    if command == "paper":
        folder, source = _paper_scenarios(tmp_path, name, assignment)
        argv = ["paper", "--scenarios", str(folder), "--out", str(out), "--fmus", str(fmu_dir)]
    else:
        argv = [command, str(source), "--set", assignment, "--fmus", str(fmu_dir)]
        argv += {"run": ["--out", str(out)], "sweep": ["--out", str(out)], "analyze": [],
                 "export": ["--format", "osp", "--out", str(out)]}[command]
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2
    given = "" if command == "paper" else f" (--set {assignment})"  # not in the file: the --set is named
    assert f"{source}{given}: {message}" in err
    assert "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_a_foreign_fmu_that_refuses_a_parameter_is_named_with_the_key(tmp_path, capsys, fmu_paths, fmu_dir):
    foreign = tmp_path / "Foreign.fmu"
    shutil.copy(fmu_paths["SatPbc"], foreign)
    out = tmp_path / "out"
    code = cli.main(["run", str(ROOT / "scenarios" / "paper_c1.toml"), "--out", str(out), "--fmus", str(fmu_dir),
                     "--set", f'controller.fmu="{foreign}"', "--set", "controller.parameters.K_c1=-1"])
    err = capsys.readouterr().err
    assert code == 2 and "controller.fmu: Foreign.fmu refused the parameters (controller.parameters.K_c1)" in err
    assert "K_c1 = -1.0 must be finite and > 0" in err and not out.exists()
