"""The sampling study: per-run verdicts against the prediction, and the limits per loop, on small synthetic summaries."""
import math

import pandas as pd
import pytest

from conftest import scenario
from orchestrator.cosim.scenario import validate
from orchestrator.studies import step_study as study


def test_compare_sets_each_run_beside_its_prediction():
    raw = scenario(stop=0.2, params={"observer_method": "euler"})
    raw["sweep"] = {"controller.step": [0.001, 0.02]}  # C1 with Euler: stable below 14.8 ms
    swept = validate(raw, "study.toml")
    summary = pd.DataFrame(dict(run=["t-001", "t-000"], converging=[True, True], activity_ratio=[0.9, 0.1],
                                final_error_l1=[0.3, 0.2], final_error_l2=[0.05, 0.01]))  # not in run order
    table = study.compare(swept, summary)
    assert list(table["run"]) == ["t-000", "t-001"] and list(table["step"]) == [0.001, 0.02]
    assert set(table["controller"]) == {"SatPbc"} and set(table["observer_method"]) == {"euler"}
    assert table["spectral_radius"][0] < 1.0 < table["spectral_radius"][1]
    assert list(table["predicted_stable"]) == [True, False]
    assert list(table["converging"]) == [True, True]
    assert list(table["agree"]) == [True, False]  # the 20 ms run converged against the prediction
    assert list(table["activity_ratio"]) == [0.1, 0.9] and list(table["final_error_l1"]) == [0.2, 0.3]
    assert table["max_stable_step"].nunique() == 1 and 0.014 < table["max_stable_step"][0] < 0.016


def test_compare_scans_the_limit_of_each_loop_timing_apart():
    raw = scenario(stop=0.2, params={"observer_method": "rk4"})
    raw["sweep"] = {"controller.timing.computation_delay": [0.0, 0.5]}  # C1 with rk4: 338 ms, and 391 ms
    summary = pd.DataFrame(dict(run=["t-000", "t-001"], converging=[True, True], activity_ratio=[0.1, 0.1],
                                final_error_l1=[0.2, 0.2], final_error_l2=[0.01, 0.01]))
    table = study.compare(validate(raw, "study.toml"), summary)
    assert list(table["max_stable_step"]) == pytest.approx([0.33828, 0.39114], rel=1e-4)


def group(controller, method, converging, predicted, max_stable_step, steps=(0.05, 0.001, 0.02, 0.01)):
    """A group of ``compare``'s table; the flags are given in ascending step order, the rows are not."""
    order = sorted(steps)
    rows = [dict(controller=controller, observer_method=method, step=s, converging=converging[order.index(s)],
                 predicted_stable=predicted[order.index(s)], max_stable_step=max_stable_step) for s in steps]
    for row in rows:
        row["agree"] = row["converging"] == row["predicted_stable"]
    return rows


@pytest.fixture
def bounds():
    table = pd.DataFrame(
        group("SatPbc", "euler", [True, True, False, False], [True, True, False, False], 0.015)
        + group("SatPbc", "rk4", [True, True, True, False], [True, True, False, False], 0.03)
        + group("SatIntPbc", "rk4", [True, True, True, False], [True, True, True, False], 0.012)
        + group("SatIntPbc", "euler", [True] * 4, [True] * 4, math.nan))
    return study.limits(table).set_index(["controller", "observer_method"])


def test_limits_agree_where_the_first_failing_step_is_the_first_unstable_one(bounds):
    row = bounds.loc[("SatPbc", "euler")]
    assert (row["last_converging_step"], row["first_non_converging_step"]) == (0.01, 0.02)
    assert row["first_predicted_unstable_step"] == 0.02 and row["max_stable_step"] == 0.015
    assert row["agree"] and row["runs_agreeing"] == "4/4" and not row["window_below_grid"]


def test_limits_disagree_where_runs_fail_later_than_predicted(bounds):
    row = bounds.loc[("SatPbc", "rk4")]
    assert (row["first_non_converging_step"], row["first_predicted_unstable_step"]) == (0.05, 0.02)
    assert not row["agree"] and row["runs_agreeing"] == "3/4" and not row["window_below_grid"]


def test_limits_flag_an_unstable_window_below_the_last_converging_step(bounds):
    row = bounds.loc[("SatIntPbc", "rk4")]
    assert row["max_stable_step"] == 0.012 < row["last_converging_step"] == 0.02
    assert row["agree"] and row["window_below_grid"]


def test_limits_of_a_group_stable_on_the_whole_grid(bounds):
    assert list(bounds.index) == [("SatPbc", "euler"), ("SatPbc", "rk4"), ("SatIntPbc", "rk4"),
                                  ("SatIntPbc", "euler")]  # groups in the order of the table
    row = bounds.loc[("SatIntPbc", "euler")]
    assert pd.isna(row["first_non_converging_step"]) and pd.isna(row["first_predicted_unstable_step"])
    assert row["last_converging_step"] == 0.05 and row["agree"] and not row["window_below_grid"]
