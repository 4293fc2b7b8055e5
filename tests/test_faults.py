"""Fault injection: signals at several points of `run` and `sweep`, then resume.

Each case starts the real command in its own session (process group), sends
a signal after a delay, and waits a bounded time. What must hold: no crash,
exit 128 + signal with "interrupted", no file at a final name that could be
taken for a result, workers gone within 5 s, and a rerun that completes the
sweep with exactly the summary of a clean one.
"""
import concurrent.futures
import concurrent.futures.process
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from helpers import group_gone, start_cli as start, wait_for

ROOT = Path(__file__).resolve().parents[1]
C1 = ROOT / "scenarios" / "paper_c1.toml"
# 8 short runs: two controllers x two observers x two steps, 2 s each
SWEEP = """name = "small"
stop_time = 2.0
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


def results_in(folder):
    """Files at final names (not the hidden ``.part`` files of atomic writes)."""
    return sorted(p.name for p in Path(folder).glob("*")) if Path(folder).exists() else []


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
    return list(Path(out).glob("small-[0-9][0-9][0-9].json"))  # a run JSON, not its .units.json sidecar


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
    assert "flexcosim sweep: interrupted; the finished runs are kept, and the same command again does the rest" \
        in err and "Traceback" not in err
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


# Resume trusts only what it can check: run in-process, on the tiny sweep of tests/test_sweep.py's kind,
# through the executor seam on a thread (no worker processes to start: what is tested is the folder).
THREADS = concurrent.futures.ThreadPoolExecutor(max_workers=1)
def _tiny_sweep(tmp_path, **sets):
    from conftest import scenario
    from orchestrator.cosim.scenario import validate

    raw = scenario(stop=0.2, **sets)
    raw["sweep"] = {"controller.step": [0.001, 0.004]}
    return validate(raw, str(tmp_path / "tiny.toml"))


def test_a_truncated_or_foreign_csv_is_not_taken_as_finished(tmp_path, fmu_dir):
    from orchestrator.studies import sweeps

    study, out, log = _tiny_sweep(tmp_path), tmp_path / "out", []
    clean = sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append)
    text = (out / "t-000.csv").read_text()
    (out / "t-000.csv").write_text(text[: len(text) // 2])  # cut short outside flexcosim
    (out / "t-001.csv").write_text(text)  # another run's table under this run's name
    again = sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append)
    assert log[-1] == "t: 2 runs, 0 already finished, 2 to run"
    pd.testing.assert_frame_equal(again, clean)


def test_a_rerun_with_other_settings_is_refused_or_replaces(tmp_path, fmu_dir, capsys):
    from orchestrator.errors import FlexcosimError
    from orchestrator.presentation.figures import Figures
    from orchestrator.studies import sweeps

    out = tmp_path / "out"
    sweeps.sweep(_tiny_sweep(tmp_path), out, fmu_dir, executor=THREADS, log=lambda line: None, figures=Figures())
    before = sorted(p.name for p in out.iterdir())
    other = _tiny_sweep(tmp_path, delay_steps=1)
    with pytest.raises(FlexcosimError, match=r"holds the runs of sweep 't' made with other settings \(they differ "
                                             r"in master.delay_steps\); run into a new folder with --out NEW_DIR, "
                                             r"or replace this one with --replace"):
        sweeps.sweep(other, out, fmu_dir, executor=THREADS, log=lambda line: None)
    assert sorted(p.name for p in out.iterdir()) == before  # nothing touched
    log = []
    summary = sweeps.sweep(other, out, fmu_dir, executor=THREADS, log=log.append, replace=True)
    # its two runs (CSV, JSON, units), summary.csv, engine.json and t_metrics.png; sweep.json is rewritten
    assert log[0] == f"t: replaced 9 files of sweep 't' in {out}" and log[-1] == "t: 2 runs, 0 already finished, 2 to run"
    assert len(summary) == 2
    assert {json.loads(p.read_text())["delay_steps"] for p in out.glob("t-[0-9][0-9][0-9].json")} == {1}


def test_a_truncated_or_foreign_parquet_is_not_taken_as_finished(tmp_path, fmu_dir):
    from orchestrator.studies import sweeps

    study, out, log = _tiny_sweep(tmp_path), tmp_path / "out", []
    clean = sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, table_format="parquet")
    assert sorted(p.name for p in out.glob("t-*.*")) == [f"t-00{i}.{e}" for i in (0, 1)
                                                         for e in ("json", "parquet", "units.json")]
    resumed = sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, table_format="parquet")
    assert log[-1] == "t: 2 runs, 2 already finished, 0 to run"
    pd.testing.assert_frame_equal(resumed, clean)
    data = (out / "t-000.parquet").read_bytes()
    (out / "t-000.parquet").write_bytes(data[: len(data) // 2])  # cut short outside flexcosim
    (out / "t-001.parquet").write_bytes(data)  # another run's table under this run's name
    again = sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, table_format="parquet")
    assert log[-1] == "t: 2 runs, 0 already finished, 2 to run"
    pd.testing.assert_frame_equal(again, clean)


def test_a_rerun_in_the_other_table_format_is_refused_or_replaces(tmp_path, fmu_dir):
    from orchestrator.errors import FlexcosimError
    from orchestrator.presentation.figures import Figures
    from orchestrator.studies import sweeps

    study, out, log = _tiny_sweep(tmp_path), tmp_path / "out", []
    sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, figures=Figures())
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["format"] == "csv"
    del manifest["format"]  # a folder made before the format was recorded holds CSV
    (out / "sweep.json").write_text(json.dumps(manifest))
    sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append)
    assert log[-1] == "t: 2 runs, 2 already finished, 0 to run"
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(FlexcosimError, match=r"holds the runs of sweep 't' made with other settings \(they differ "
                                             r"in format \(csv, now parquet\)\); run into a new folder"):
        sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, table_format="parquet")
    assert sorted(p.name for p in out.iterdir()) == before  # nothing touched
    sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, table_format="parquet", replace=True)
    assert log[-3] == f"t: replaced 9 files of sweep 't' in {out}" and log[-1] == "t: 2 runs, 0 already finished, 2 to run"
    assert not list(out.glob("t-*.csv")) and len(list(out.glob("t-*.parquet"))) == 2
    assert json.loads((out / "sweep.json").read_text())["format"] == "parquet"


def test_leftovers_of_killed_processes_are_removed_by_the_next_run(tmp_path, fmu_dir):
    import tempfile

    from orchestrator.cosim.unpacked import remove_dead_unpacked
    from orchestrator.studies import sweeps

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)  # a process that has exited
    out = tmp_path / "out"
    out.mkdir()
    stale_part = out / f".t-000.csv.{pid}-0a1b2c3d.part"
    stale_part.write_text("half a table")
    live_part = out / f".t-001.csv.{os.getpid()}-0a1b2c3d.part"  # another writer, still at work
    live_part.write_text("being written")
    unpacked = Path(tempfile.mkdtemp(prefix=f"flexcosim-fmu-{pid}-SatPbc-"))
    sweeps.sweep(_tiny_sweep(tmp_path), out, fmu_dir, executor=THREADS, log=lambda line: None)
    assert not stale_part.exists() and live_part.exists()
    assert not unpacked.exists() and remove_dead_unpacked() == []


def test_a_figure_that_fails_keeps_the_data_and_exits_3(tmp_path, fmu_dir, capsys):
    """alpha_l1 = 1e308 makes the control figure's axis singular (a LinAlgError in matplotlib)."""
    from orchestrator import cli
    from orchestrator.cosim import results

    out = tmp_path / "out"
    code = cli.main(["run", str(C1), "--out", str(out), "--fmus", str(fmu_dir), "--set", "stop_time=0.2",
                     "--set", "controller.parameters.alpha_l1=1e308"])
    err = capsys.readouterr().err
    assert code == 3 and "the results are written to" in err and "paper_c1_control.png: LinAlgError" in err
    assert "Traceback" not in err
    res = results.read(out / "paper_c1.csv", verify=True)  # the data are there, and whole
    assert res.diverged and res.reason.startswith("controller.") and res.reason.endswith(" = nan")  # a runaway
    assert len(res.table) == 2 and res.info["postprocess_failures"] == ["paper_c1_control.png"]
    assert res.info["metrics"]["converging"] is False


def test_metrics_that_fail_keep_the_data_and_are_named(tmp_path, fmu_dir, capsys, monkeypatch):
    from orchestrator import cli
    from orchestrator.cosim import results
    from orchestrator.cosim import metrics

    def broken(*args, **kwargs):
        raise KeyError("plant.q_l1")

    monkeypatch.setattr(metrics, "compute", broken)
    out = tmp_path / "out"
    code = cli.main(["run", str(C1), "--out", str(out), "--fmus", str(fmu_dir), "--set", "stop_time=0.2"])
    err = capsys.readouterr().err
    assert code == 3 and "metrics: KeyError: 'plant.q_l1'" in err
    res = results.read(out / "paper_c1.csv", verify=True)
    assert res.info["postprocess_failures"] == ["metrics"] and res.info["metrics"] == {}
    assert (out / "paper_c1_positions.png").is_file()  # the figures do not need the metrics


def test_a_signal_reaching_the_workers_of_a_sweep_comes_back_as_an_interrupt(tmp_path, fmu_dir, study):
    """SIGTERM to the whole group reaches the workers too: their Interrupted must survive the trip back."""
    out = tmp_path / "out"
    process = start(*sweep_args(study, out, fmu_dir))
    assert wait_for(lambda: len(_finished_runs(out)) >= 1, 60), "no run finished"
    os.killpg(process.pid, signal.SIGTERM)
    _, err = process.communicate(timeout=20)
    assert process.returncode == 128 + signal.SIGTERM, err
    assert "interrupted" in err and "Traceback" not in err
    assert group_gone(process.pid, 5)


def _workers_of(pid):
    """The pool's worker processes of a sweep: its children started by multiprocessing's spawn."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(c) for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]


@pytest.mark.parametrize("signum, exit_code, said", [(signal.SIGKILL, 4, "worker process died"),
                                                     (signal.SIGTERM, 128 + signal.SIGTERM, "interrupted")])
def test_a_signal_to_one_worker_ends_the_sweep_and_a_rerun_resumes_exactly(tmp_path, fmu_dir, study, clean_summary,
                                                                           signum, exit_code, said):
    """SIGKILL to a worker is a lost worker (exit 4); SIGTERM, whether it finds it in a run or between two, an interrupt."""
    out = tmp_path / "out"
    process = start(*sweep_args(study, out, fmu_dir))
    assert wait_for(lambda: len(_finished_runs(out)) >= 1, 60), "no run finished"
    os.kill(_workers_of(process.pid)[0], signum)
    _, err = process.communicate(timeout=20)
    assert process.returncode == exit_code, err
    assert said in err and "Traceback" not in err
    assert group_gone(process.pid, 5), "workers left running"
    assert not (out / "summary.csv").exists()
    finished = len(_finished_runs(out))
    rerun = subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, sweep_args(study, out, fmu_dir))],
                           capture_output=True, text=True, cwd=ROOT)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{finished} already finished, {len(clean_summary) - finished} to run" in rerun.stdout + rerun.stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "summary.csv"), clean_summary)


class _BreakingExecutor(concurrent.futures.Executor):
    """Does the runs submitted ``good`` (counted from 1) at once; the others fail as in a pool whose worker died."""

    def __init__(self, good=(1,)):
        self.submitted, self.good = 0, good

    def submit(self, fn, *args):
        self.submitted += 1
        future = concurrent.futures.Future()
        if self.submitted in self.good:
            future.set_result(fn(*args))
        else:
            future.set_exception(concurrent.futures.process.BrokenProcessPool("a worker died"))
        return future


def test_a_stop_signal_comes_before_the_broken_pool_it_caused(tmp_path, fmu_dir):
    """A group's SIGTERM also ends a worker waiting between runs: the sweep must say interrupted, not crash."""
    from orchestrator.cosim.interrupts import Interrupted, StopRequest
    from orchestrator.errors import WorkerLost
    from orchestrator.execution import execute
    from orchestrator.studies import sweeps

    out = tmp_path / "out"
    with pytest.raises(WorkerLost, match=r"run t-001: its worker process died \(BrokenProcessPool: a worker died\); "
                                         r"the runs finished before it are kept"):
        sweeps.sweep(_tiny_sweep(tmp_path), out, fmu_dir, executor=_BreakingExecutor(), log=lambda line: None)
    assert [p.name for p in out.glob("t-[0-9][0-9][0-9].json")] == ["t-000.json"]

    stop = StopRequest()
    stop._handle(signal.SIGTERM, None)
    broken = _BreakingExecutor(good=())
    specs = sweeps.plan(_tiny_sweep(tmp_path), tmp_path / "other", fmu_dir).pending
    with pytest.raises(Interrupted) as raised:
        execute.execute(specs, broken, stop=stop)
    assert raised.value.signum == signal.SIGTERM


def test_a_run_that_finished_beside_a_broken_one_is_written(tmp_path, fmu_dir):
    """Both futures end in one wait; the first submitted is the broken one, the second is still kept."""
    from orchestrator.errors import WorkerLost
    from orchestrator.studies import sweeps

    out = tmp_path / "out"
    with pytest.raises(WorkerLost, match=r"run t-000: its worker process died"):
        sweeps.sweep(_tiny_sweep(tmp_path), out, fmu_dir, executor=_BreakingExecutor(good=(2,)), log=lambda line: None)
    assert [p.name for p in out.glob("t-[0-9][0-9][0-9].json")] == ["t-001.json"]


def test_a_worker_that_dies_while_the_pool_waits_for_it_ends_the_sweep(tmp_path, fmu_dir):
    """A worker killed while it sends its result leaves the pool waiting for the rest of that message: the
    sweep's own watch of its workers must end it (here a run that never ends, and a dead worker)."""
    from orchestrator.errors import WorkerLost
    from orchestrator.execution import execute
    from orchestrator.studies import sweeps

    executor = type("Stuck", (concurrent.futures.Executor,),
                    {"submit": lambda self, fn, *args: concurrent.futures.Future()})()  # futures never done
    specs = sweeps.plan(_tiny_sweep(tmp_path), tmp_path / "out", fmu_dir).pending
    watched = iter([None, None, "process 4242 killed by SIGKILL"])
    started = time.monotonic()
    with pytest.raises(WorkerLost, match=r"a worker process died \(process 4242 killed by SIGKILL\) under one of "
                                         r"the runs t-000, t-001; the runs finished before are kept"):
        execute.execute(specs, executor, lost=lambda: next(watched))
    assert time.monotonic() - started < 2


def test_the_local_pool_tells_a_dead_worker(tmp_path):
    from orchestrator.execution import executors

    with executors.open_backend(2, None, None, None) as backend:
        assert backend.executor.submit(os.getpid).result(timeout=60) and backend.lost() is None
        victim = next(iter(backend.executor._processes.values()))
        os.kill(victim.pid, signal.SIGKILL)
        assert wait_for(lambda: backend.lost() == f"process {victim.pid} killed by SIGKILL", 10)


DIES_SENDING = """
import sys, time
sys.path.insert(0, {tests!r})
import helpers
from orchestrator.execution import executors
backend = executors.open_backend(2, None, None, None)
future = backend.executor.submit(helpers.die_sending_a_result)
deadline = time.monotonic() + 30
while not backend.lost() and time.monotonic() < deadline:
    time.sleep(0.05)
print(backend.lost(), flush=True)
backend.abort()
print(type(future.exception(timeout=5)).__name__, flush=True)
backend.close()
"""


def test_a_worker_killed_while_sending_its_result_does_not_hang_the_pool():
    """The pool's reader would wait for the rest of that message for ever, in ``abort`` and at exit."""
    done = subprocess.run([sys.executable, "-c", DIES_SENDING.format(tests=str(ROOT / "tests"))], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lost, error = done.stdout.strip().rsplit("\n", 1)
    assert lost.startswith("process ") and lost.endswith(" killed by SIGKILL") and error == "BrokenProcessPool"


STARTING_WORKERS = """
import os, signal
from orchestrator.execution import executors
signal.signal(signal.SIGINT, lambda signum, frame: None)  # this process lives on; its workers must too
with executors.open_backend(2, None, None, None) as backend:
    futures = [backend.executor.submit(os.getpid) for _ in range(2)]
    os.killpg(os.getpgid(0), signal.SIGINT)  # Ctrl-C to the group while the workers are still importing
    print(all(f.result(timeout=60) > 0 for f in futures), backend.lost())
"""


def test_a_ctrl_c_while_the_workers_start_does_not_end_them():
    """Until its initializer ignores SIGINT a worker would die of it, printing a traceback (seen in CI)."""
    done = subprocess.run([sys.executable, "-c", STARTING_WORKERS], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, start_new_session=True)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert done.stdout.split() == ["True", "None"]


IDLE_WORKER = """
import os, signal, time
from orchestrator.execution import executors
got = []
signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
with executors.open_backend(2, None, None, None) as backend:
    idle = backend.executor.submit(os.getpid).result(timeout=60)  # that worker now waits for a run
    os.kill(idle, signal.SIGTERM)
    deadline = time.monotonic() + 5
    while not got and time.monotonic() < deadline:
        time.sleep(0.02)
    print(got == [signal.SIGTERM], backend.lost() is None)
"""


def test_a_sigterm_that_finds_a_worker_between_runs_is_passed_on_to_the_sweep():
    """The worker does not die of it (a lost worker) nor keep it for a run that may never come."""
    done = subprocess.run([sys.executable, "-c", IDLE_WORKER], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True"]


BROKEN_POOL = """
import os, signal, time
from orchestrator.execution import executors
got, lost = [], []
signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
for trial in range(4):  # the forwarded signal came in about 1 of 3 trials
    with executors.open_backend(2, None, None, None) as backend:
        backend.executor.submit(os.getpid).result(timeout=60)
        victim = next(iter(backend.executor._processes.values()))
        os.kill(victim.pid, signal.SIGKILL)  # the pool breaks and ends the other worker itself
        deadline = time.monotonic() + 10
        while backend.lost() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        lost.append(backend.lost() == f"process {victim.pid} killed by SIGKILL")
    time.sleep(0.5)
print(all(lost), got == [])
"""


def test_a_broken_pool_ending_its_workers_sends_the_sweep_no_sigterm():
    """A worker killed: the pool ends the others itself. They must not take that for a SIGTERM from outside and
    pass it on to the sweep (before, the sweep's own process got SIGTERM: run in pytest, it ended pytest)."""
    done = subprocess.run([sys.executable, "-c", BROKEN_POOL], cwd=ROOT, capture_output=True, text=True, timeout=60,
                          start_new_session=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True"]


ORPHANED_WORKER = """
import ctypes, os, signal, subprocess, sys, time
ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER: orphans below come here
got = []
signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
worker = ("import sys, time; from orchestrator.execution import worker; worker.forward_sigterm(); "
          "print('ready', flush=True); time.sleep(30)")
middle = ("import subprocess, sys; w = subprocess.Popen([sys.executable, '-c', sys.argv[1]], stdout=subprocess.PIPE, "
          "stderr=subprocess.DEVNULL); "
          "w.stdout.readline(); print(w.pid, flush=True)")  # the worker's sweep: it leaves it at once
pid = int(subprocess.run([sys.executable, "-c", middle, worker], capture_output=True, text=True).stdout)
os.kill(pid, signal.SIGTERM)  # the orphan, now this process's child
deadline, status = time.monotonic() + 10, None
while status is None and time.monotonic() < deadline:
    done, raw = os.waitpid(pid, os.WNOHANG)
    status = raw if done else None
    time.sleep(0.02)
if status is None:
    os.kill(pid, signal.SIGKILL)
print(status is not None and os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM, got == [])
"""


def test_a_sigterm_to_a_worker_whose_sweep_is_gone_reaches_nobody_else():
    """An orphaned worker (its sweep ended; adopted by a subreaper) ends of SIGTERM as by default, and does not
    send it on to its new parent (before: the subreaper got it, which on a desktop is the session manager)."""
    done = subprocess.run([sys.executable, "-c", ORPHANED_WORKER], cwd=ROOT, capture_output=True, text=True,
                          timeout=60, start_new_session=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True"]


@pytest.mark.parametrize("manifest", ["[1]", "null", "{not json", '{"name": 3}'])
def test_a_damaged_sweep_json_is_refused_and_replace_removes_the_runs(tmp_path, fmu_dir, manifest):
    from orchestrator.errors import FlexcosimError
    from orchestrator.studies import sweeps

    out, study = tmp_path / "out", _tiny_sweep(tmp_path)
    sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=lambda line: None)
    (out / "sweep.json").write_text(manifest)
    with pytest.raises(FlexcosimError, match=r"holds the runs of another sweep made with other settings \(its "
                                             r"sweep.json cannot be read\)"):
        sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=lambda line: None)
    log = []
    sweeps.sweep(study, out, fmu_dir, executor=THREADS, log=log.append, replace=True)
    assert log[0].startswith("t: replaced 8 files") and log[-1] == "t: 2 runs, 0 already finished, 2 to run"
