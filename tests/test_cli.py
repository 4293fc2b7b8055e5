"""The command line end to end: outputs of run/analyze/list/paper/build, and bad input.

``flexcosim`` starts the console entry in its own interpreter, once per command shape; ``in_process``
calls the same ``cli.main`` in the test's process, for the cases that need no interpreter of their own.
"""
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from orchestrator import cli
from orchestrator.cosim import results
from orchestrator.cosim.scenario import expand, load
from orchestrator.studies import hardware, paper

ROOT = Path(__file__).resolve().parents[1]
C1 = str(ROOT / "scenarios" / "paper_c1.toml")


def flexcosim(*args):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, args)], capture_output=True,
                          text=True)


@pytest.fixture
def in_process(capsys):
    """``in_process(*args)``: ``cli.main`` in this process, returned like a finished subprocess."""
    def main(*args):
        argv = [str(a) for a in args]
        code = cli.main(argv)
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(argv, code, out, err)

    return main


def test_run_writes_csv_figures_and_prints_metrics(tmp_path, fmu_dir):
    done = flexcosim("run", C1, "--out", tmp_path, "--fmus", fmu_dir, "--set", "stop_time=2",
                     "--set", "controller.parameters.observer_method=euler", "--set", "controller.step=0.005")
    assert done.returncode == 0, done.stderr
    assert "paper_c1: completed" in done.stdout and "final_error_l1" in done.stdout
    assert {p.name for p in tmp_path.iterdir()} == {"paper_c1.csv", "paper_c1.json", "paper_c1.units.json",
                                                    "paper_c1_positions.png", "paper_c1_control.png"}
    units = pd.read_json(tmp_path / "paper_c1.units.json", typ="series")  # the sidecar, as pandas users read it
    assert units["time"] == "s" and units["plant.q_l1"] == "rad" and units["controller.i_m1"] == "A"
    meta = json.loads((tmp_path / "paper_c1.json").read_text())
    assert meta["versions"]["flexcosim"] and meta["fmus"]["plant"]["file"] == "FlexJointPlant.fmu"
    assert meta["fmus"]["plant"]["path"] == str((Path(fmu_dir) / "FlexJointPlant.fmu").resolve())
    assert meta["parameters"]["controller"]["alpha_l1"] == 0.8 and meta["parameters"]["plant"]["a1"] == 0.148
    assert meta["resolved_scenario"]["controller"]["fmu"] == "SatPbc"
    res = results.read(tmp_path / "paper_c1.csv")
    assert res.table.time.iloc[-1] == 2.0 and res.info["controller_step"] == 0.005
    assert res.info["metrics"]["converging"] is True


def test_analyze_json_has_the_documented_keys(fmu_dir):
    done = flexcosim("analyze", C1, "--json", "--set", "controller.parameters.observer_method=euler")
    data = json.loads(done.stdout)
    assert {"conditions", "eigenvalues", "hurwitz", "spectral_radius", "max_stable_step"} <= set(data)
    assert data["hurwitz"] is True and data["max_stable_step"] == pytest.approx(0.0148, rel=0.01)


def test_list_shows_every_fmu_and_variable(in_process, fmu_dir):
    done = in_process("list", "--fmus", fmu_dir)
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
def test_bad_input_exits_non_zero_naming_the_problem(in_process, tmp_path, fmu_dir, args, message):
    done = in_process("run", C1, "--out", tmp_path, "--fmus", fmu_dir, *args)
    assert done.returncode == 2
    assert message in done.stderr and "Traceback" not in done.stderr
    assert not list(tmp_path.glob("*.csv"))


def test_build_fmi3_from_the_command_line(tmp_path):
    done = flexcosim("build", "--fmi", "3", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    from orchestrator.registry import MODELS

    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == sorted(f"{name}.fmu" for name in MODELS)
    assert flexcosim("build", "--fmi", "3", "--out", tmp_path).stdout.count("up to date") == len(MODELS)


def test_missing_scenario_file(in_process, tmp_path):
    done = in_process("analyze", tmp_path / "nope.toml")
    assert done.returncode == 2 and "no such scenario file" in done.stderr


@pytest.mark.parametrize("name", ["paper_c1", "paper_c2", "paper_c3", "paper_int", "pi_pbc"])
def test_every_experiment_scenario_runs(in_process, tmp_path, fmu_dir, name):
    done = in_process("run", ROOT / "scenarios" / f"{name}.toml", "--out", tmp_path, "--fmus", fmu_dir,
                     "--set", "stop_time=1")
    assert done.returncode == 0, done.stderr
    assert f"{name}: completed" in done.stdout


#: The reduced study's controller steps [s]: they straddle the Euler limits of C1 (14.8 ms) and Prop. 3
#: (44.4 ms), and 0.5 s lies in C1's stable RK4 window above its first crossing (338 ms), which a probe checks.
STUDY_STEPS = (0.005, 0.016, 0.05, 0.5)
STUDY_STOP, EXPERIMENT_STOP = 5.0, 2.0
HARDWARE_STEPS = (0.001, 0.005)


def _rewrite(path, pattern, line):
    text, count = re.subn(pattern, line, path.read_text(), flags=re.MULTILINE)
    assert count == 1, f"{path.name}: {pattern}"
    path.write_text(text)


def reduced_scenarios(folder):
    """The paper's scenarios with shorter runs and a smaller step study, in ``folder``."""
    shutil.copytree(ROOT / "scenarios", folder)
    for path in folder.glob("*.toml"):
        study = path.stem == paper.STUDY
        _rewrite(path, r"^stop_time = .*$", f"stop_time = {STUDY_STOP if study else EXPERIMENT_STOP}")
        if study:
            _rewrite(path, r'^"controller\.step" = .*$', f'"controller.step" = {list(STUDY_STEPS)}')
        if path.stem == hardware.STUDY:
            _rewrite(path, r'^"controller\.step" = .*$', f'"controller.step" = {list(HARDWARE_STEPS)}')
    return folder


def test_paper_reproduces_the_experiments_and_the_agreement(tmp_path, fmu_dir):
    """The headline command: the five experiments, a reduced study, the probe, report.md."""
    scenarios = reduced_scenarios(tmp_path / "scenarios")
    out = tmp_path / "out"
    done = flexcosim("paper", "--out", out, "--fmus", fmu_dir, "--jobs", "2", "--scenarios", scenarios)
    assert done.returncode == 0, done.stderr
    report = (out / "report.md").read_text()
    assert "on every limit and on every probe: **yes**" in report
    runs = len(expand(load(scenarios / f"{paper.STUDY}.toml")))
    assert runs == 2 * 2 * len(STUDY_STEPS)  # two controllers, two observer methods
    assert f"{runs} of {runs} swept runs" in report
    for name in paper.EXPERIMENTS:
        assert (out / f"{name}_positions.png").is_file() and (out / f"{name}.csv").is_file()
        assert f"({name}_control.png)" in report
        assert results.read(out / f"{name}.csv").table.time.iloc[-1] == EXPERIMENT_STOP
    assert len(list((out / "step_study").glob("step_study-*.csv"))) == runs
    assert (out / "step_study" / "summary.csv").is_file()
    comparison = pd.read_csv(out / "step_study_comparison.csv")
    assert set(comparison["converging"]) == {True, False}  # the grid has runs on both sides of a limit
    hardware_runs = pd.read_csv(out / hardware.STUDY / "summary.csv")
    assert len(hardware_runs) == 3 * len(HARDWARE_STEPS) * 4  # resolutions x steps x controllers
    assert (out / hardware.STUDY / hardware.FIGURE).is_file() and f"({hardware.STUDY}/{hardware.FIGURE})" in report
    claims_table = report.split("## The paper's claims")[1].split("### The hardware study")[0]
    rows = [line for line in claims_table.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) == 1 + 4 and all("**" in row for row in rows[1:])  # a computed verdict in every row
    for name in hardware.EXPERIMENTS:
        assert results.read(out / f"{name}.csv").table.time.iloc[-1] == EXPERIMENT_STOP


def test_run_of_a_sweep_scenario_says_it_runs_the_base_only(tmp_path, fmu_dir, capsys):
    from orchestrator import cli

    code = cli.main(["run", str(ROOT / "scenarios" / "step_study.toml"), "--out", str(tmp_path), "--fmus", str(fmu_dir),
                     "--set", "stop_time=0.1"])
    err = capsys.readouterr().err
    assert code == 0 and "has a [sweep] table (controller.fmu, controller.parameters.observer_method, " \
                         "controller.step); this runs its base scenario only" in err
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["step_study.csv"]


def test_version_and_subcommand_descriptions(capsys):
    from orchestrator import __version__, cli

    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"flexcosim {__version__}"
    for name, sub in cli.make_parser()._subparsers._group_actions[0].choices.items():
        assert sub.description and sub.description.endswith("."), name


@pytest.mark.parametrize("argv", [["run", "scenarios/paper_c1.toml", "--bogus"], ["analyze", "x.ssp", "--out", "o"]])
def test_an_unknown_option_is_reported_with_the_commands_own_usage(capsys, argv):
    from orchestrator import cli

    with pytest.raises(SystemExit) as done:
        cli.main(argv)
    err = capsys.readouterr().err
    assert done.value.code == 2 and err.startswith(f"usage: flexcosim {argv[0]} ")
    assert f"flexcosim {argv[0]}: error: unrecognized arguments: {' '.join(argv[2:])}" in err


@pytest.mark.parametrize("sets, problem", [
    (["stop_tim=2"], "paper_c1.toml (--set stop_tim=2): stop_tim: unknown key (did you mean 'stop_time'?)"),
    (["controller.parameters.K_c1=1", "controller.parameters.K_c1=-1"],  # the last one counts
     "paper_c1.toml (--set controller.parameters.K_c1=-1): controller.parameters.K_c1: SatPbc (controller): K_c1"),
    (["stop_time=2"], None)])
def test_a_problem_of_a_set_key_names_the_set(capsys, sets, problem):
    """The key is not in the file: the message says which --set gave it."""
    from orchestrator import cli

    code = cli.main(["analyze", "scenarios/paper_c1.toml", *[a for s in sets for a in ("--set", s)], "--json"])
    err = capsys.readouterr().err
    if problem is None:
        assert code == 0 and "(--set" not in err, err
    else:
        assert code == 2 and problem in err, err


def test_outside_a_checkout_fmus_go_to_a_user_cache_and_the_command_says_where(tmp_path, fmu_dir):
    """Run from another folder: nothing is built into ./build there; the FMUs go to the cache, named on stderr."""
    cache, work = tmp_path / "cache", tmp_path / "work"
    work.mkdir()
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    shutil.copytree(fmu_dir, cache / "flexcosim" / "fmus")  # built already: the test checks where, not the build
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", C1, "--out", "-", "--set", "stop_time=0.05"],
                          capture_output=True, text=True, cwd=work, env=env)
    assert done.returncode == 0, done.stderr
    assert f"FMUs in {cache / 'flexcosim' / 'fmus'} (a per-user cache" in done.stderr
    assert not (work / "build").exists() and list(work.iterdir()) == []  # --out -: no files either
    table = pd.read_csv(io.StringIO(done.stdout))
    assert len(table) == 51 and table["time"].iloc[-1] == 0.05 and "plant.q_l1" in table
    assert "paper_c1: completed; 51 rows" in done.stderr


@pytest.mark.parametrize("sets, code, status", [([], 0, "completed"),
                                               (["master.divergence_limit=1.05"], 1, "diverged at t = ")])
def test_a_reader_that_leaves_early_takes_neither_the_status_nor_the_exit_code(fmu_dir, sets, code, status):
    """`flexcosim run ... --out - | head -3`: the status is on stderr before the table, and a diverged run still
    exits 1 when its reader closed the pipe (before, the status was lost and the exit was 0)."""
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(C1), "--out", "-", "--fmus", str(fmu_dir),
               "--set", "stop_time=2", *[a for s in sets for a in ("--set", s)]]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    head = [process.stdout.readline() for _ in range(3)]
    process.stdout.close()  # as head does
    err = process.stderr.read().decode()
    assert process.wait(timeout=60) == code, err
    assert head[0].startswith(b"time,plant.q_l1,") and f"paper_c1: {status}" in err and "Traceback" not in err


def test_a_parquet_run_reads_back_bit_identical_to_the_csv_run_with_its_units(in_process, tmp_path, fmu_dir):
    import pyarrow.parquet as pq

    args = ("run", C1, "--out", tmp_path, "--fmus", fmu_dir, "--set", "stop_time=0.2")
    assert in_process(*args).returncode == 0
    csv = results.read(tmp_path / "paper_c1.csv", verify=True)
    done = in_process(*args, "--format", "parquet")
    assert done.returncode == 0, done.stderr
    assert f"-> {tmp_path / 'paper_c1.parquet'}" in done.stdout
    assert not (tmp_path / "paper_c1.csv").exists()  # the JSON describes the Parquet table now, not a stale CSV
    path = tmp_path / "paper_c1.parquet"
    back = results.read(path, verify=True)
    assert list(back.table.columns) == list(csv.table.columns) and len(back.table) == 201
    assert np.array_equal(back.table.to_numpy().view(np.uint64), csv.table.to_numpy().view(np.uint64))
    meta = json.loads((tmp_path / "paper_c1.json").read_text())
    assert "csv" not in meta and meta["parquet"] == dict(rows=201, bytes=path.stat().st_size,
                                                         sha256=results.file_digest(path))
    sidecar = json.loads((tmp_path / "paper_c1.units.json").read_text())
    schema = pq.read_schema(path)
    assert {f.name: f.metadata[b"unit"].decode() for f in schema} == sidecar
    assert pd.read_parquet(path).attrs["units"] == sidecar == back.table.attrs["units"] == csv.table.attrs["units"]
    assert sidecar["plant.q_l1"] == "rad" and sidecar["controller.i_m1"] == "A"


def test_parquet_to_stdout_is_refused(in_process, tmp_path, fmu_dir):
    done = in_process("run", C1, "--out", "-", "--format", "parquet", "--fmus", fmu_dir, "--set", "stop_time=0.2")
    assert done.returncode == 2 and done.stdout == ""
    assert "--out - writes the table to stdout as CSV; --format parquet needs a folder (--out DIR)" in done.stderr


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_parquet_without_pyarrow_is_a_clear_error_before_anything_runs(in_process, tmp_path, fmu_dir, monkeypatch,
                                                                       command):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # `import pyarrow` raises ImportError
    scenario = ROOT / "scenarios" / ("paper_c1.toml" if command == "run" else "step_study.toml")
    done = in_process(command, scenario, "--out", tmp_path / "out", "--format", "parquet", "--fmus", fmu_dir,
                      "--set", "stop_time=0.2")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert ("error: the parquet format needs pyarrow, which is not installed: pip install pyarrow (or pip install "
            "'flexcosim[parquet]')") in done.stderr
    assert not (tmp_path / "out").exists()
