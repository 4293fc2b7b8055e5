"""The command line end to end: outputs of run/analyze/list, and bad input."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cosim import results

ROOT = Path(__file__).resolve().parents[1]
C1 = str(ROOT / "scenarios" / "paper_c1.toml")


def flexcosim(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


def test_run_writes_csv_figures_and_prints_metrics(tmp_path, fmu_dir):
    done = flexcosim("run", C1, "--out", tmp_path, "--fmus", fmu_dir, "--set", "stop_time=2",
                     "--set", "controller.parameters.observer_method=euler", "--set", "controller.step=0.005")
    assert done.returncode == 0, done.stderr
    assert "paper_c1: completed" in done.stdout and "final_error_l1" in done.stdout
    assert {p.name for p in tmp_path.iterdir()} == {"paper_c1.csv", "paper_c1.json", "paper_c1_positions.png",
                                                    "paper_c1_control.png"}
    res = results.read(tmp_path / "paper_c1.csv")
    assert res.table.time.iloc[-1] == 2.0 and res.info["controller_step"] == 0.005
    assert res.info["metrics"]["converging"] is True


def test_analyze_json_has_the_documented_keys(fmu_dir):
    done = flexcosim("analyze", C1, "--json", "--set", "controller.parameters.observer_method=euler")
    data = json.loads(done.stdout)
    assert {"conditions", "eigenvalues", "hurwitz", "spectral_radius", "max_stable_step"} <= set(data)
    assert data["hurwitz"] is True and data["max_stable_step"] == pytest.approx(0.0148, rel=0.01)


def test_list_shows_every_fmu_and_variable(fmu_dir):
    done = flexcosim("list", "--fmus", fmu_dir)
    assert done.returncode == 0
    for model in ("FlexJointPlant", "PiPbc", "SatPbc", "SatIntPbc"):
        assert model in done.stdout
    assert "observer_method" in done.stdout and "N.m.s/rad" in done.stdout


@pytest.mark.parametrize("args, message", [
    (["--set", "stop_tim=3"], "stop_tim: unknown key (did you mean 'stop_time'?)"),
    (["--set", "controller.step='fast'"], "controller.step: must be a finite number, got 'fast'"),
    (["--set", "controller.step=0.0015"], "controller.step: must be an integer multiple N >= 1 of plant.step"),
    (["--set", "plant.fmu=missing/Plant.fmu"], "plant.fmu: FMU file not found"),
    (["--set", "plant.step=-0.001"], "plant.step: must be > 0"),
    (["--set", "stop_time=0"], "stop_time: must be > 0"),
    (["--set", "stop_time"], "--set 'stop_time': expected KEY=VALUE"),
    (["--set", "controller.parameters.alpha_11=0.5"], "SatPbc (controller) has no parameter 'alpha_11'; did you mean alpha_m1, alpha_l1"),
    (["--set", "controller.parameters.alpha_l1='big'"], "alpha_l1 is Real, got str"),
    (["--set", "controller.parameters.observer_method=midpoint"], "observer_method = 'midpoint' must be"),
])
def test_bad_input_exits_non_zero_naming_the_problem(tmp_path, fmu_dir, args, message):
    done = flexcosim("run", C1, "--out", tmp_path, "--fmus", fmu_dir, *args)
    assert done.returncode == 2
    assert message in done.stderr and "Traceback" not in done.stderr
    assert not list(tmp_path.glob("*.csv"))


def test_build_fmi3_from_the_command_line(tmp_path):
    done = flexcosim("build", "--fmi", "3", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == ["FlexJointPlant.fmu", "PiPbc.fmu", "SatIntPbc.fmu",
                                                              "SatPbc.fmu"]
    assert flexcosim("build", "--fmi", "3", "--out", tmp_path).stdout.count("up to date") == 4


def test_missing_scenario_file(tmp_path):
    done = flexcosim("analyze", tmp_path / "nope.toml")
    assert done.returncode == 2 and "no such scenario file" in done.stderr


@pytest.mark.parametrize("name", ["paper_c1", "paper_c2", "paper_c3", "paper_int", "pi_pbc"])
def test_every_experiment_scenario_runs(tmp_path, fmu_dir, name):
    done = flexcosim("run", ROOT / "scenarios" / f"{name}.toml", "--out", tmp_path, "--fmus", fmu_dir,
                     "--set", "stop_time=1")
    assert done.returncode == 0, done.stderr
    assert f"{name}: completed" in done.stdout


def test_paper_reproduces_the_experiments_and_the_agreement(tmp_path, fmu_dir):
    """The headline command, in full: five experiments, the 56-run study, the probe, report.md."""
    done = flexcosim("paper", "--out", tmp_path, "--fmus", fmu_dir, "--jobs", "2")
    assert done.returncode == 0, done.stderr
    report = (tmp_path / "report.md").read_text()
    assert "on every limit and on every probe: **yes**" in report
    assert "56 of 56 swept runs" in report
    for name in ("paper_c1", "paper_c2", "paper_c3", "paper_int", "pi_pbc"):
        assert (tmp_path / f"{name}_positions.png").is_file() and (tmp_path / f"{name}.csv").is_file()
        assert f"({name}_control.png)" in report
    assert len(list((tmp_path / "step_study").glob("step_study-*.csv"))) == 56
    assert (tmp_path / "step_study" / "summary.csv").is_file()
