"""Sweeps on Dask: a LocalCluster and a scheduler and worker started by hand give the local pool's summary.csv
byte for byte; Ctrl-C and SIGKILL behave as with local processes; workers read no file of the client's; bad
choices of where to run are refused (exit 2)."""
import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from helpers import group_gone, start_cli as start
from orchestrator import cli
from orchestrator.cosim.resolve import resolve
from orchestrator.cosim.scenario import validate
from orchestrator import storage
from orchestrator.errors import FlexcosimError
from orchestrator.execution import runspecs, worker
from orchestrator.studies import sweeps

ROOT = Path(__file__).resolve().parents[1]
# 4 runs of 1.5 s: two controllers x two observers
SWEEP = """name = "small"
stop_time = 1.5
output_interval = 0.01
[plant]
fmu = "FlexJointPlant"
step = 0.001
[controller]
fmu = "SatPbc"
step = 0.002
[sweep]
"controller.fmu" = ["SatPbc", "SatIntPbc"]
"controller.parameters.observer_method" = ["euler", "rk4"]
"""


def flexcosim(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, **kwargs)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "small.toml"
    path.write_text(SWEEP)
    return path


@pytest.fixture(scope="module")
def pool_summary(tmp_path_factory, study, fmu_dir):
    """summary.csv of the sweep on 2 local processes: the bytes every other backend must give."""
    out = tmp_path_factory.mktemp("pool")
    done = flexcosim("sweep", study, "--out", out, "--fmus", fmu_dir, "--jobs", 2)
    assert done.returncode == 0, done.stderr
    return (out / "summary.csv").read_bytes()


def test_a_local_cluster_gives_the_local_pools_summary(tmp_path, study, fmu_dir, pool_summary):
    done = flexcosim("sweep", study, "--out", tmp_path, "--fmus", fmu_dir, "--cluster", "local", "--jobs", 2)
    assert done.returncode == 0, done.stderr
    assert "small: running on a Dask LocalCluster of 2 workers" in done.stdout
    assert "Traceback" not in done.stderr and "Port 8787" not in done.stderr
    assert (tmp_path / "summary.csv").read_bytes() == pool_summary
    rerun = flexcosim("sweep", study, "--out", tmp_path, "--fmus", fmu_dir, "--cluster", "local")
    assert "4 runs, 4 already finished, 0 to run" in rerun.stdout and "running on" not in rerun.stdout


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """A scheduler and one worker (one process, one thread), started with dask's own command line."""
    folder = tmp_path_factory.mktemp("cluster")
    env = dict(os.environ, PYTHONPATH=str(ROOT), FLEXCOSIM_CACHE=str(folder / "cache"))
    dask = [sys.executable, "-m", "dask"]
    logs = {name: open(folder / f"{name}.log", "w") for name in ("scheduler", "worker")}
    processes = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                   "--dashboard-address", "127.0.0.1:0", "--scheduler-file", folder / "scheduler.json"],
                                  stdout=logs["scheduler"], stderr=subprocess.STDOUT, cwd=folder, env=env)]
    try:
        deadline = time.monotonic() + 60
        while not (folder / "scheduler.json").is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads((folder / "scheduler.json").read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        processes.append(subprocess.Popen([*dask, "worker", address, "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard", "--host", "127.0.0.1"],
                                          stdout=logs["worker"], stderr=subprocess.STDOUT, cwd=folder, env=env))
        yield address
    finally:
        for process in reversed(processes):  # ours, by their ids
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for handle in logs.values():
            handle.close()


def test_a_scheduler_and_worker_started_by_hand_give_the_local_pools_summary(tmp_path, study, fmu_dir, pool_summary,
                                                                           scheduler):
    done = flexcosim("sweep", study, "--out", tmp_path, "--fmus", fmu_dir, "--scheduler", scheduler)
    assert done.returncode == 0, done.stderr
    assert f"small: running on the Dask cluster at {scheduler}" in done.stdout
    assert (tmp_path / "summary.csv").read_bytes() == pool_summary


def test_ctrl_c_on_a_local_cluster_exits_130_and_a_rerun_resumes_exactly(tmp_path, study, fmu_dir, pool_summary):
    out = tmp_path / "out"
    process = start("sweep", study, "--out", out, "--fmus", fmu_dir, "--cluster", "local", "--jobs", 2)
    deadline = time.monotonic() + 60
    while not list(out.glob("small-[0-9][0-9][0-9].json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole group, Dask's workers too
    sent = time.monotonic()
    _, err = process.communicate(timeout=20)
    assert time.monotonic() - sent < 5, err
    assert process.returncode == 130 and "flexcosim sweep: interrupted" in err and "Traceback" not in err, err
    assert group_gone(process.pid, 5), "Dask workers left running"
    finished = len(list(out.glob("small-[0-9][0-9][0-9].json")))
    assert 1 <= finished < 4 and not (out / "summary.csv").exists(), (finished, err)
    rerun = flexcosim("sweep", study, "--out", out, "--fmus", fmu_dir, "--jobs", 2)  # the local pool resumes it
    assert f"{finished} already finished, {4 - finished} to run" in rerun.stdout, rerun.stderr
    assert (out / "summary.csv").read_bytes() == pool_summary


def test_a_killed_sweep_on_a_local_cluster_takes_its_workers_with_it(tmp_path, study, fmu_dir):
    out = tmp_path / "out"
    process = start("sweep", study, "--out", out, "--fmus", fmu_dir, "--cluster", "local", "--jobs", 2)
    deadline = time.monotonic() + 60
    while not list(out.glob("small-[0-9][0-9][0-9].json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    process.kill()
    process.communicate(timeout=20)
    assert group_gone(process.pid, 5), "orphaned Dask workers"


def test_an_unreachable_scheduler_is_bad_input_within_seconds(tmp_path, study, capsys):
    with socket.socket() as probe:  # a port that nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    began = time.monotonic()
    code = cli.main(["sweep", str(study), "--out", str(tmp_path / "out"), "--scheduler", f"tcp://127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert code == 2 and time.monotonic() - began < 15
    assert f"--scheduler tcp://127.0.0.1:{port}: cannot connect to a Dask scheduler there within 5 s" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()  # nothing written


@pytest.mark.parametrize("args, message", [
    (["--cluster", "k8s"], "argument --cluster: invalid choice: 'k8s' (choose from local)"),
    (["--cluster", "local", "--scheduler", "tcp://127.0.0.1:8786"],
     "argument --scheduler: not allowed with argument --cluster"),
    (["--jobs", "2", "--scheduler", "tcp://127.0.0.1:8786"], "--jobs does not apply with --scheduler"),
    (["--jobs", "0"], "--jobs must be a whole number >= 1, got 0"),
])
def test_where_to_run_is_checked(tmp_path, study, capsys, args, message):
    try:
        code = cli.main(["sweep", str(study), "--out", str(tmp_path / "out"), *args])
    except SystemExit as exit:  # argparse's own refusals
        code = exit.code
    err = capsys.readouterr().err
    assert code == 2 and message.replace("(choose from local)", "") in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_worker_reads_no_file_of_the_clients(tmp_path, fmu_dir, monkeypatch):
    """A foreign FMU travels as bytes; flexcosim's own models are built from the worker's sources."""
    client = tmp_path / "client"
    client.mkdir()
    shutil.copy(fmu_dir / "FlexJointPlant.fmu", client / "Plant.fmu")
    raw = {"name": "w", "stop_time": 0.2, "plant": {"fmu": "Plant.fmu", "step": 0.001},
           "controller": {"fmu": "SatPbc", "step": 0.001}}
    point = resolve(validate(raw, str(client / "w.toml")))
    spec = runspecs.Planner(tmp_path / "out", fmu_dir).spec(point.scenario, {})
    (name, sha, path), = spec.shipped
    assert name == "plant" and Path(path) == client / "Plant.fmu"
    blobs = {sha: worker.fmu_bytes(path, sha)}
    here, _ = worker.work(spec, blobs)  # this machine: the client's FMU folder is used as it is
    shutil.rmtree(client)  # the worker of another machine has neither the scenario's folder ...
    remote = dataclasses.replace(spec, fmu_dir=str(tmp_path / "not-on-this-machine"))  # ... nor the FMU folder
    monkeypatch.setenv(storage.CACHE_ENV, str(tmp_path / "cache"))
    res, failures = worker.work(remote, blobs)
    assert failures == {} and res.status == "completed" and res.info["metrics"]["converging"] is not None
    pd.testing.assert_frame_equal(res.table, here.table)
    assert (tmp_path / "cache" / "shipped" / f"{sha}.fmu").is_file() and \
        (tmp_path / "cache" / "fmus" / "SatPbc.fmu").is_file()
    assert not (tmp_path / "out").exists()  # the worker wrote no result
    other = dataclasses.replace(remote, digests=(spec.digests[0], "0123456789abcdef"))
    with pytest.raises(FlexcosimError, match=r"its flexcosim builds SatPbc \(FMI 2\) with digest \w+, the client "
                                             r"planned with 0123456789abcdef: install the same flexcosim"):
        worker.work(other, blobs)
    with pytest.raises(FlexcosimError, match="the FMU's bytes were not sent with the run"):
        worker.work(remote, {})

