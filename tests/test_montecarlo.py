"""Monte Carlo studies: the [montecarlo] table checked, samples reproducible by index, outcomes counted apart,
NaN-free statistics, resumption, the command line end to end, and a Dask LocalCluster once."""
import concurrent.futures
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import scenario
from helpers import start_cli as start
from orchestrator import cli
from orchestrator.cosim.scenario import ScenarioError, load, validate
from orchestrator.presentation.figures import Figures
from orchestrator.studies import montecarlo as mc
from orchestrator.studies import sampling

ROOT = Path(__file__).resolve().parents[1]
MC_C1 = ROOT / "scenarios" / "mc_c1.toml"
THREADS = concurrent.futures.ThreadPoolExecutor(max_workers=1)


def study(tmp_path, table, stop=0.2, **raw):
    data = scenario(stop=stop, **raw)
    data["montecarlo"] = table
    return validate(data, str(tmp_path / "mc.toml"))


def problems(tmp_path, table, **raw):
    with pytest.raises(ScenarioError) as caught:
        mc.check(study(tmp_path, table, **raw), samples=2, seed=0)
    return "\n".join(caught.value.problems)


@pytest.mark.parametrize("table, message", [
    ({"plant.parameters.D_m1": {"gauss": [1, 2]}}, "montecarlo.plant.parameters.D_m1: must name one distribution"),
    ({"plant.parameters.D_m1": {"normal": [1.0]}}, "montecarlo.plant.parameters.D_m1.normal: must be [mean, std]"),
    ({"plant.parameters.D_m1": {"normal": [1.0, 0.0]}}, "D_m1.normal: std must be > 0, got 0.0"),
    ({"plant.parameters.D_m1": {"uniform": [2.0, 1.0]}}, "D_m1.uniform: upper must be > lower"),
    ({"plant.parameters.D_m1": {"lognormal": [0.0, "x"]}}, "D_m1.lognormal: must be [mu, sigma]"),
    ({"plant.parameters.D_m1": {"truncnormal": [0.0, 1.0]}}, "a mean of 0 has no sign to keep"),
    ({"plant.parameters.D_m1": {"normal": [1.0, 0.1], "lower": 0}}, "D_m1.lower: unknown key for normal"),
    ({"controller.parameters.observer_method": {"normal": [1.0, 0.1]}},
     "montecarlo.controller.parameters.observer_method: samples numbers, but controller.parameters.observer_method "
     "is 'rk4' in the scenario"),
    ({"samplng": "lhs", "plant.parameters.D_m1": {"normal": [8.0, 0.1]}},
     "montecarlo.samplng: unknown setting (did you mean 'sampling'?)"),
    ({"sampling": "halton", "plant.parameters.D_m1": {"normal": [8.0, 0.1]}},
     "montecarlo.sampling: must be one of random, sobol, lhs"),
    ({"name": {"normal": [1.0, 0.1]}}, "montecarlo.name: cannot be sampled"),
    ({}, "montecarlo: samples nothing"),
])
def test_a_bad_table_is_refused_naming_the_key(tmp_path, table, message):
    with pytest.raises(ScenarioError, match="mc.toml: ") as caught:
        study(tmp_path, table, params={"observer_method": "rk4"})
    assert message in str(caught.value)


def test_keys_are_checked_at_their_median_and_settings_are_required(tmp_path):
    found = problems(tmp_path, {"plant.parameters.D_mm1": {"normal": [1.0, 0.1]}})
    assert "montecarlo.plant.parameters.D_mm1: with plant.parameters.D_mm1 = 1 (its distribution's median) the " \
           "scenario is invalid: plant.parameters.D_mm1: FlexJointPlant (plant) has no parameter 'D_mm1'" in found
    found = problems(tmp_path, {"master.delay_steps": {"uniform": [0.0, 2.0]}})
    assert "montecarlo.master.delay_steps: with master.delay_steps = 1 (its distribution's median)" in found
    assert "must be an integer >= 0, got 1.0" in found
    ok = study(tmp_path, {"plant.parameters.D_m1": {"normal": [8.0, 0.1]}})
    with pytest.raises(ScenarioError, match=r"montecarlo: samples: give --samples or samples = \.\.\. in "
                                            r"\[montecarlo\]\n.*montecarlo: seed: must be a whole number >= 0"):
        mc.check(ok, None, -1)
    both = scenario()
    both.update(sweep={"controller.step": [0.001]}, montecarlo={"plant.parameters.D_m1": {"normal": [8.0, 0.1]}})
    with pytest.raises(ScenarioError, match="a scenario has .sweep. or .montecarlo., not both"):
        validate(both, "both.toml")


def test_bad_input_through_the_command_line_exits_2(tmp_path, capsys, fmu_dir):
    code = cli.main(["montecarlo", str(MC_C1), "--samples", "2", "--seed", "1", "--out", str(tmp_path / "o"),
                     "--fmus", str(fmu_dir), "--set", 'montecarlo.plant.parameters.k_s1={ normal = [9.0, -1.0] }'])
    err = capsys.readouterr().err
    assert code == 2 and "montecarlo.plant.parameters.k_s1.normal: std must be > 0, got -1.0" in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()
    code = cli.main(["montecarlo", str(MC_C1), "--samples", "2", "--set", "plant.parameters.b=0.1",
                     "--out", str(tmp_path / "o")])
    assert code == 2 and "--set plant.parameters.b: this key is sampled" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["random", "sobol", "lhs"])
def test_sample_i_is_the_same_whatever_n(method):
    table = validate({**scenario(), "montecarlo": {"sampling": method, "block": 4,
                                                   "plant.parameters.D_m1": {"truncnormal": [8.0, 4.0]},
                                                   "plant.parameters.k_s1": {"uniform": [8.0, 10.0]},
                                                   "plant.parameters.I_m1": {"lognormal": [-1.5, 0.2]}}}).montecarlo
    ten, later = sampling.draw(table, 7, 0, 10), sampling.draw(table, 7, 5, 13)
    assert ten[5:] == later[:5] and ten != sampling.draw(table, 8, 0, 10)
    assert ten == sampling.draw(table, 7, 0, 10)
    values = np.array([list(v.values()) for v in sampling.draw(table, 7, 0, 64)])
    assert (values[:, 0] > 0).all() and values[:, 0].min() < 4.0  # truncated at 0, keeping the sign
    assert ((values[:, 1] >= 8.0) & (values[:, 1] <= 10.0)).all() and (values[:, 2] > 0).all()
    if method == "random":  # SeedSequence(S).spawn(n)[i] for every n > i
        child = np.random.SeedSequence(7).spawn(4)[3]
        assert np.array_equal(np.random.default_rng(child).random(3), sampling.unit_points("random", 3, 7, 3, 4)[0])
    if method == "lhs":  # each block of 4 is a Latin hypercube: one point in each quarter of every axis
        cube = sampling.unit_points("lhs", 3, 7, 4, 8, block=4)
        assert (np.sort(np.floor(cube * 4), axis=0) == np.arange(4)[:, None]).all()
    assert sampling.median(validate({**scenario(), "montecarlo": {"x.y": {"lognormal": [-1.5, 0.2]}}},
                                    ).montecarlo.distributions[0][1]) == pytest.approx(np.exp(-1.5))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory, fmu_dir):
    """A study with every outcome: b breaks a1*a2 > b^2 in some samples, a low state_limit stops others."""
    folder = tmp_path_factory.mktemp("mixed")
    table = {"sampling": "random", "plant.parameters.b": {"uniform": [0.05, 0.12]},
             "master.state_limit": {"uniform": [0.01, 2.0]}}
    return folder, mc.montecarlo(study(folder, table), folder / "out", fmu_dir, samples=10, seed=2, executor=THREADS,
                                 log=lambda line: None, figures=Figures())


def test_rejected_and_diverged_samples_are_counted_apart_with_their_reason(mixed):
    folder, result = mixed
    table, counts = result.table, result.statistics["counts"]
    assert sum(counts.values()) == len(table) == 10
    assert counts["rejected"] >= 1 and counts["diverged"] >= 1 and counts["completed"] >= 1
    rejected = table[table["outcome"] == "rejected"]
    assert (rejected["plant.parameters.b"] ** 2 >= 0.148 * 0.073).all()
    assert rejected["status"].str.fullmatch(r"rejected: plant\.parameters\.b: FlexJointPlant \(plant\): a1\*a2 = "
                                            r"0\.010804 must exceed b\^2 = \S+ so that M_l stays positive "
                                            r"definite").all()
    assert result.statistics["rejected_by_key"] == {"plant.parameters.b": counts["rejected"]}
    assert rejected["final_error_l1"].isna().all()
    assert not any((folder / "out" / f"{run}.json").exists() for run in rejected["run"])  # never run
    diverged = table[table["outcome"] == "diverged"]
    assert diverged["status"].str.contains("> master.state_limit").all() and not diverged["converging"].any()
    ran = counts["completed"] + counts["diverged"]
    assert result.statistics["converging"] == dict(probability=(table["converging"] == True).sum() / ran,  # noqa
                                                   converging=int((table["converging"] == True).sum()), of=ran)  # noqa
    assert pd.read_csv(folder / "out" / "montecarlo.csv")["outcome"].tolist() == table["outcome"].tolist()
    assert (folder / "out" / "t_histograms.png").is_file() and (folder / "out" / "t_scatter.png").is_file()


def test_statistics_are_free_of_nan(mixed):
    folder, result = mixed

    def refuse(constant):
        raise ValueError(f"{constant} in montecarlo.json")

    stats = json.loads((folder / "out" / "montecarlo.json").read_text(), parse_constant=refuse)
    assert stats == json.loads(json.dumps(result.statistics))
    completed = result.table[result.table["outcome"] == "completed"]
    for name, summary in stats["metrics"].items():
        values = pd.to_numeric(completed[name]).to_numpy(dtype=float)
        assert summary["n"] + summary["not_finite"] == len(completed)
        finite = values[np.isfinite(values)]
        if summary["n"]:
            assert summary["q05"] <= summary["q50"] <= summary["q95"]
            assert summary["q50"] == pytest.approx(np.median(finite))
            assert summary["mean"] == pytest.approx(finite.mean())
        else:
            assert summary["q50"] is None and summary["mean"] is None
    # 0.2 s is too short to settle: a settling time is NaN in every run, and no statistic takes it
    assert stats["metrics"]["settling_time_l1"]["n"] == 0 and stats["metrics"]["settling_time_l1"]["not_finite"] > 0
    assert set(stats["metrics"]).isdisjoint({"converging", "diverged", "diverged_at", "plant.parameters.b"})


def test_a_rerun_redoes_only_the_missing_samples_and_n_can_grow(tmp_path, fmu_dir):
    table = {"sampling": "sobol", "plant.parameters.D_m1": {"truncnormal": [8.435, 0.8435]}}
    log, out = [], tmp_path / "out"
    first = mc.montecarlo(study(tmp_path, table), out, fmu_dir, samples=3, seed=4, executor=THREADS, log=log.append)
    assert log[-1] == "t: 3 samples (sobol, seed 4, 1 keys), 0 already finished, 0 rejected, 3 to run"
    (out / "t-00001.json").unlink()
    grown = mc.montecarlo(study(tmp_path, table), out, fmu_dir, samples=5, seed=4, executor=THREADS, log=log.append)
    assert log[-1] == "t: 5 samples (sobol, seed 4, 1 keys), 2 already finished, 0 rejected, 3 to run"
    pd.testing.assert_frame_equal(grown.table.iloc[:3], first.table)
    fresh = mc.montecarlo(study(tmp_path, table), tmp_path / "fresh", fmu_dir, samples=5, seed=4, executor=THREADS,
                          log=log.append)
    assert (out / "montecarlo.csv").read_bytes() == (tmp_path / "fresh" / "montecarlo.csv").read_bytes()
    assert fresh.statistics == grown.statistics
    with pytest.raises(Exception, match=r"made with other settings \(they differ in montecarlo\.seed\)"):
        mc.montecarlo(study(tmp_path, table), out, fmu_dir, samples=5, seed=5, executor=THREADS, log=log.append)


def test_a_failed_run_is_counted_apart_and_run_again(tmp_path, fmu_dir, monkeypatch):
    from orchestrator.cosim import metrics

    def broken(*args, **kwargs):
        raise KeyError("plant.q_l1")

    table, out = {"plant.parameters.D_m1": {"truncnormal": [8.435, 0.8435]}}, tmp_path / "out"
    with monkeypatch.context() as patch:
        patch.setattr(metrics, "compute", broken)  # the runs go on a thread of this process: they see it
        failed = mc.montecarlo(study(tmp_path, table), out, fmu_dir, samples=2, seed=1, executor=THREADS,
                               log=lambda line: None, engine="fmu")
    assert failed.statistics["counts"] == dict(completed=0, diverged=0, failed=2, rejected=0)
    assert (failed.table["status"] == "failed: metrics: KeyError: 'plant.q_l1'").all()
    assert failed.statistics["converging"] == dict(probability=None, converging=0, of=0)
    assert not list(out.glob("t-*.json"))  # nothing kept: the next run tries them again
    log = []
    again = mc.montecarlo(study(tmp_path, table), out, fmu_dir, samples=2, seed=1, executor=THREADS, log=log.append,
                          engine="fmu")
    assert log[-1].endswith("0 already finished, 0 rejected, 2 to run")
    assert again.statistics["counts"]["completed"] == 2


def test_the_command_line_runs_interrupts_and_resumes_with_jobs_2(tmp_path, fmu_dir):
    """mc_c1, 8 samples of 1 s on 2 local processes: Ctrl-C after the first sample, then a rerun completes it."""
    out = tmp_path / "out"
    args = ["montecarlo", MC_C1, "--samples", 8, "--seed", 5, "--jobs", 2, "--set", "stop_time=1", "--out", out,
            "--fmus", fmu_dir]
    process = start(*args)
    deadline = time.monotonic() + 60
    while not list(out.glob("mc_c1-[0-9]*[0-9].json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=20)
    assert process.returncode == 130 and "flexcosim montecarlo: interrupted" in err and "Traceback" not in err
    finished = len(list(out.glob("mc_c1-[0-9]*[0-9].json")))
    assert 1 <= finished < 8 and not (out / "montecarlo.csv").exists()

    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stdout.splitlines() if "already finished" in x)
    rejected = int(line.split(" rejected")[0].rsplit(" ", 1)[1])
    assert f"{finished} already finished, {rejected} rejected, {8 - finished - rejected} to run" in line
    assert "montecarlo: " in done.stdout and "8 samples: " in done.stdout
    table = pd.read_csv(out / "montecarlo.csv")
    assert table["sample"].tolist() == list(range(8)) and set(table["outcome"]) <= {"completed", "rejected"}
    assert (table["plant.parameters.D_m1"] > 0).all()
    # sample i does not depend on N or on the number of workers: 3 samples on 1 thread give the first 3 rows
    few = mc.montecarlo(load(MC_C1, ["stop_time=1"]), tmp_path / "few", fmu_dir, samples=3, seed=5, executor=THREADS,
                        log=lambda line: None)
    pd.testing.assert_frame_equal(few.table, table.iloc[:3], check_dtype=False)


def test_a_local_dask_cluster_gives_the_same_table(tmp_path, fmu_dir):
    table = {"sampling": "lhs", "plant.parameters.k_s1": {"truncnormal": [9.0, 0.9]},
             "plant.parameters.D_l2": {"truncnormal": [0.03, 0.003]}}
    runs = {}
    for where, kwargs in (("pool", dict(jobs=2)), ("cluster", dict(cluster="local", jobs=2))):
        runs[where] = mc.montecarlo(study(tmp_path, table, stop=0.5), tmp_path / where, fmu_dir, samples=4, seed=9,
                                    log=lambda line: None, **kwargs)
    assert (tmp_path / "pool" / "montecarlo.csv").read_bytes() == (tmp_path / "cluster" / "montecarlo.csv").read_bytes()
    assert runs["pool"].statistics == runs["cluster"].statistics


def test_tables_in_parquet_need_tables_and_a_folder_of_that_format(tmp_path, fmu_dir):
    from orchestrator.errors import FlexcosimError

    table, out = {"plant.parameters.D_m1": {"normal": [8.435, 0.8435]}}, tmp_path / "out"
    run = dict(samples=2, seed=1, executor=THREADS, log=lambda line: None)
    with pytest.raises(FlexcosimError, match="table format 'parquet': a study keeps the samples' tables only with "
                                             r"--tables \(tables=True\)"):
        mc.montecarlo(study(tmp_path, table), out, fmu_dir, table_format="parquet", **run)
    assert not out.exists()
    metrics_only = mc.montecarlo(study(tmp_path, table), out, fmu_dir, **run)
    assert json.loads((out / "sweep.json").read_text())["format"] is None  # no tables: any format may follow
    kept = mc.montecarlo(study(tmp_path, table), out, fmu_dir, tables=True, table_format="parquet", **run)
    assert sorted(p.name for p in out.glob("*.parquet")) == ["t-00000.parquet", "t-00001.parquet"]
    pd.testing.assert_frame_equal(kept.table, metrics_only.table)
    assert json.loads((out / "sweep.json").read_text())["format"] == "parquet"
    mc.montecarlo(study(tmp_path, table), out, fmu_dir, **run)  # metrics only again: the tables stay
    with pytest.raises(FlexcosimError, match=r"they differ in format \(parquet, now csv\)"):
        mc.montecarlo(study(tmp_path, table), out, fmu_dir, tables=True, **run)
