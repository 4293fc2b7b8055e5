"""Sweeps: exactly the runs of the cartesian product, a summary row each, and resumption."""
import pandas as pd

from conftest import scenario
from orchestrator.experiments import sweeps
from orchestrator.cosim.scenario import validate


def test_sweep_runs_the_product_and_resumes(tmp_path, fmu_dir):
    raw = scenario(stop=0.2)
    raw["sweep"] = {"controller.step": [0.001, 0.004], "controller.parameters.observer_method": ["euler", "rk4"]}
    study = validate(raw, "sweep.toml")
    log = []
    summary = sweeps.sweep(study, tmp_path, fmu_dir, jobs=2, log=log.append)
    assert log[-1] == "t: 4 runs, 0 already finished, 4 to run"
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["summary.csv"] + [f"t-00{i}.csv" for i in range(4)]
    assert list(summary["controller.step"]) == [0.001, 0.001, 0.004, 0.004]
    assert list(summary["controller.parameters.observer_method"]) == ["euler", "rk4", "euler", "rk4"]
    assert summary["converging"].notna().all() and (tmp_path / "t_metrics.png").is_file()
    assert pd.read_csv(tmp_path / "summary.csv").shape == summary.shape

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
    sweeps.sweep(changed, tmp_path, fmu_dir, jobs=2, log=log.append)
    assert log[-1] == "t: 4 runs, 0 already finished, 4 to run"  # a changed scenario is not reused
