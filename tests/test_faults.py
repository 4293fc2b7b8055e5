"""Fault injection: signals at several points of `run` and `sweep`, then resume.

Each case starts the real command in its own session (process group), sends
a signal after a delay, and waits a bounded time. What must hold: no crash,
exit 128 + signal with "interrupted", no file at a final name that could be
taken for a result, workers gone within 5 s, and a rerun that completes the
sweep with exactly the summary of a clean one.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
C1 = ROOT / "scenarios" / "paper_c1.toml"
# 8 short runs: two controllers x two observers x two steps, 3 s each
SWEEP = """name = "small"
stop_time = 3.0
output_interval = 0.01
[plant]
fmu = "FlexJointPlant"
step = 0.001
[controller]
fmu = "SatPbc"
step = 0.001
[sweep]
"controller.fmu" = ["SatPbc", "SatIntPbc"]
"controller.parameters.observer_method" = ["euler", "rk4"]
"controller.step" = [0.001, 0.002]
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "small.toml"
    path.write_text(SWEEP)
    return path


def start(*args):
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=ROOT)


def group_gone(pgid, within):
    """True once no process of the group is left, polled for ``within`` seconds."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def results_in(folder):
    """Files at final names (not the hidden ``.part`` files of atomic writes)."""
    return sorted(p.name for p in Path(folder).glob("*")) if Path(folder).exists() else []


def wait_for(predicate, within):
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("signum, delay", [(signal.SIGINT, 0.3), (signal.SIGINT, 1.5), (signal.SIGTERM, 1.5)])
def test_a_signal_during_run_exits_cleanly_and_leaves_no_result(tmp_path, fmu_dir, signum, delay):
    out = tmp_path / "out"
    process = start("run", C1, "--out", out, "--fmus", fmu_dir)
    time.sleep(delay)
    process.send_signal(signum)
    _, err = process.communicate(timeout=20)
    assert process.returncode == 128 + signum, err
    assert "flexcosim run: interrupted" in err and "Traceback" not in err
    assert results_in(out) == []


def sweep_args(study, out, fmu_dir):
    return ["sweep", study, "--out", out, "--fmus", fmu_dir, "--jobs", "2"]


@pytest.fixture(scope="module")
def clean_summary(tmp_path_factory, fmu_dir, study):
    out = tmp_path_factory.mktemp("clean")
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, sweep_args(study, out, fmu_dir))],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return pd.read_csv(out / "summary.csv")


def _finished_runs(out):
    return list(Path(out).glob("small-*.json"))


@pytest.mark.parametrize("signum, target", [(signal.SIGINT, "group"), (signal.SIGINT, "parent"),
                                            (signal.SIGTERM, "parent")])
def test_an_interrupted_sweep_stops_its_workers_and_resumes_exactly(tmp_path, fmu_dir, study, clean_summary, signum,
                                                                   target):
    out = tmp_path / "out"
    process = start(*sweep_args(study, out, fmu_dir))
    assert wait_for(lambda: len(_finished_runs(out)) >= 1, 60), "no run finished"
    (os.killpg if target == "group" else os.kill)(process.pid, signum)
    sent = time.monotonic()
    _, err = process.communicate(timeout=20)
    assert time.monotonic() - sent < 5
    assert process.returncode == 128 + signum, err
    assert "interrupted" in err and "Traceback" not in err
    assert group_gone(process.pid, 5), "workers left running"
    assert not (out / "summary.csv").exists()
    finished = len(_finished_runs(out))
    assert 1 <= finished < len(clean_summary)

    rerun = subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, sweep_args(study, out, fmu_dir))],
                           capture_output=True, text=True, cwd=ROOT)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{finished} already finished, {len(clean_summary) - finished} to run" in rerun.stdout + rerun.stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "summary.csv"), clean_summary)


def test_a_killed_sweep_takes_its_workers_with_it(tmp_path, fmu_dir, study):
    out = tmp_path / "out"
    process = start(*sweep_args(study, out, fmu_dir))
    assert wait_for(lambda: len(_finished_runs(out)) >= 1, 60), "no run finished"
    process.kill()
    process.communicate(timeout=20)
    assert group_gone(process.pid, 5), "orphaned workers"
