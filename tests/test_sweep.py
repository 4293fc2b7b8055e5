"""Sweeps: exactly the runs of the cartesian product, a summary row each, resumption, any executor."""
import concurrent.futures
import json
from pathlib import Path

import pandas as pd
import pytest

from conftest import scenario
from orchestrator.cosim.scenario import ScenarioError, validate
from orchestrator.execution import execute
from orchestrator.presentation.figures import Figures, key_unit
from orchestrator.studies import sweeps


def swept(stop=0.2, **sweep):
    raw = scenario(stop=stop)
    raw["sweep"] = {"controller.step": [0.001, 0.004], "controller.parameters.observer_method": ["euler", "rk4"]}
    raw["sweep"].update(sweep)
    return raw


def files(folder):
    return sorted(p.relative_to(folder) for p in Path(folder).rglob("*"))


def test_sweep_runs_the_product_and_resumes(tmp_path, fmu_dir):
    raw = swept()
    study = validate(raw, "sweep.toml")
    log = []
    summary = sweeps.sweep(study, tmp_path, fmu_dir, jobs=2, log=log.append, figures=Figures())
    assert log[-1] == "t: 4 runs, 0 already finished, 4 to run"
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["summary.csv"] + [f"t-00{i}.csv" for i in range(4)]
    assert list(summary["controller.step"]) == [0.001, 0.001, 0.004, 0.004]
    assert list(summary["controller.parameters.observer_method"]) == ["euler", "rk4", "euler", "rk4"]
    assert list(summary.columns[:4]) == ["run", "controller.step", "controller.parameters.observer_method", "status"]
    assert summary["converging"].notna().all() and (tmp_path / "t_metrics.png").is_file()
    assert pd.read_csv(tmp_path / "summary.csv").shape == summary.shape
    planned = sweeps.plan(study, tmp_path, fmu_dir)
    assert planned.pending == () and sorted(planned.finished) == list(summary["run"])
    assert [json.loads((tmp_path / f"{s.name}.json").read_text())["spec_hash"] for s in planned.specs] == \
        [s.key for s in planned.specs]  # the key planned is the key the run records

    log.clear()
    again = sweeps.sweep(study, tmp_path, fmu_dir, jobs=2, log=log.append)
    assert log[-1] == "t: 4 runs, 4 already finished, 0 to run"
    pd.testing.assert_frame_equal(again, summary)

    (tmp_path / "t-002.json").unlink()
    log.clear()
    sweeps.sweep(study, tmp_path, fmu_dir, jobs=1, log=log.append)
    assert log[-1] == "t: 4 runs, 3 already finished, 1 to run"
    changed = validate({**raw, "stop_time": 0.1}, "sweep.toml")
    log.clear()
    sweeps.sweep(changed, tmp_path, fmu_dir, jobs=2, log=log.append, replace=True)
    assert log[-1] == "t: 4 runs, 0 already finished, 4 to run"  # a changed scenario is not reused


def test_execute_on_threads_gives_the_process_pool_summary(tmp_path, fmu_dir):
    study = validate(swept(**{"controller.parameters.observer_method": ["euler"]}), "sweep.toml")
    processes = sweeps.sweep(study, tmp_path / "processes", fmu_dir, jobs=2, log=lambda _: None, engine="fmu")
    planned = sweeps.plan(study, tmp_path / "threads", fmu_dir)
    sweeps.claim_folder(study, tmp_path / "threads")
    seen = []
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        results = execute.execute(planned.pending, pool, progress=seen.append)
    assert sorted(name for name, _, _ in results) == ["t-000", "t-001"] and seen == results
    threads = sweeps.summarize(study, planned, results)
    pd.testing.assert_frame_equal(threads, processes)
    assert files(tmp_path / "threads") == [f for f in files(tmp_path / "processes") if f != Path("engine.json")]


def test_plan_is_pure_and_gives_absolute_paths(tmp_path, monkeypatch, fmu_dir):
    monkeypatch.chdir(tmp_path)
    study = validate(swept(), "sweep.toml")
    first, second = sweeps.plan(study, "out", "fmus"), sweeps.plan(study, "out", "fmus")
    assert files(tmp_path) == []
    assert first.specs == second.specs and first.finished == second.finished == {}
    assert [s.name for s in first.pending] == [f"t-00{i}" for i in range(4)]
    assert first.specs[1].values == {"controller.step": 0.001, "controller.parameters.observer_method": "rk4"}
    assert first.specs[1].source == "sweep.toml [sweep run 1]" and first.specs[1].raw["name"] == "t-001"
    for spec in first.specs:
        assert Path(spec.out_dir) == tmp_path.resolve() / "out" and Path(spec.fmu_dir) == tmp_path.resolve() / "fmus"
    # the keys do not depend on whether the FMUs are built yet
    assert [s.key for s in first.specs] == [s.key for s in sweeps.plan(study, "out", fmu_dir).specs]
    assert len({s.key for s in first.specs}) == 4


def test_a_bad_swept_value_fails_in_plan_before_anything_is_written(tmp_path):
    study = validate(swept(**{"controller.parameters.K_c1": [5.0, -1.0]}), "sweep.toml")
    for call in (sweeps.plan, sweeps.sweep):
        with pytest.raises(ScenarioError, match=r"sweep\.toml \[sweep run 1\]: controller\.parameters\.K_c1"):
            call(study, tmp_path / "out", tmp_path / "fmus")
    assert files(tmp_path) == []


def test_the_sweep_figure_names_the_units_of_its_axes():
    from orchestrator.cosim.scenario import load
    from orchestrator.cosim import metrics

    scenario = load(Path(__file__).resolve().parents[1] / "scenarios" / "hardware_study.toml")
    assert key_unit(scenario, "controller.step") == "s"
    assert key_unit(scenario, "plant.parameters.F_s1") == "N.m"
    assert key_unit(scenario, "encoder.parameters.noise_std_q_l1") == "rad"
    assert key_unit(scenario, "resolution") == ""  # a bundle axis: labels, no unit
    assert [metrics.unit(m) for m in ("final_error_l2", "chatter_i_m1", "tv_i_m2", "iae_l1", "converging")] == \
        ["rad", "A/s", "A", "rad.s", ""]
