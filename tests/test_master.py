"""The master's sampled-data semantics, checked against the equations row by row."""
import json
import math
import os
import re
import stat

import numpy as np
import pytest

from conftest import scenario
from fmus.controller import pi_pbc, sat_pbc
from fmus.plant.flexjoint import PlantParameters
from fmus.plant import flexjoint
from orchestrator.cosim import results
from orchestrator.registry import MODELS
from orchestrator.analysis.reference import simulate

Q = ["plant.q_l1", "plant.q_l2", "plant.q_m1", "plant.q_m2"]
XC = ["controller.x_cl1", "controller.x_cl2", "controller.x_cm1", "controller.x_cm2"]
U = ["controller.i_m1", "controller.i_m2"]
APPLIED = ["plant.i_m1", "plant.i_m2"]  # the plant's inputs: the commands it was given


def recording_inputs(raw):
    """``raw`` recording every output and the plant's inputs too."""
    return dict(raw, record=["plant", "controller"] + APPLIED)


def test_cosimulation_converges_to_the_monolithic_reference_at_first_order(cosim):
    ref = simulate(sat_pbc, sat_pbc.Parameters(), PlantParameters(), 2.0, output_step=0.008)
    errors = []
    for h_c in (0.008, 0.004, 0.002):
        raw = scenario(h_c=h_c, h_p=0.0005, stop=2.0)
        raw["output_interval"] = 0.008
        table = cosim(raw).table
        errors.append(np.abs(table[Q].to_numpy() - ref[Q].to_numpy()).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print("max |q - q_ref|:", errors, "observed orders:", orders)
    assert errors[-1] < 5e-3
    assert np.all(np.abs(orders - 1.0) < 0.1)


def test_gauss_seidel_samples_then_applies_without_delay(cosim):
    P = sat_pbc.Parameters()
    t = cosim(scenario(h_c=0.01, stop=0.5)).table
    samples = t[np.isclose(t.time % 0.01, 0) | np.isclose(t.time % 0.01, 0.01)]
    for _, row in samples.iloc[:30].iterrows():
        assert list(row[U]) == pytest.approx(sat_pbc.control(P, list(row[XC]), list(row[Q])), rel=1e-13)


def test_jacobi_reads_the_command_before_the_new_measurement(cosim):
    """Jacobi: u_k = g(y(t_{k-1}), x_c(t_k)), one sample of lag on the feedthrough path."""
    P = sat_pbc.Parameters()
    t = cosim(scenario(h_c=0.001, stop=0.3, algorithm="jacobi")).table
    for k in range(1, 200):
        expected = sat_pbc.control(P, list(t[XC].iloc[k]), list(t[Q].iloc[k - 1]))
        assert list(t[U].iloc[k]) == pytest.approx(expected, rel=1e-13)
    gs = cosim(scenario(h_c=0.001, stop=0.3)).table
    assert not np.allclose(gs[U].to_numpy(), t[U].to_numpy())


def test_jacobi_equals_one_sample_of_delay_for_a_static_controller(cosim):
    """For the stateless PI-PBC, the Jacobi lag is exactly delay_steps = 1 under gauss-seidel."""
    jacobi = cosim(recording_inputs(scenario("PiPbc", h_c=0.005, stop=2.0, algorithm="jacobi"))).table
    delayed = cosim(recording_inputs(scenario("PiPbc", h_c=0.005, stop=2.0, delay_steps=1))).table
    plain = cosim(scenario("PiPbc", h_c=0.005, stop=2.0)).table
    # the plant's trajectory and the commands it was given; its torques are read before (jacobi) or
    # after (gauss-seidel) the new command is set, and H_c at different moments
    applied = [c for c in jacobi if c.startswith("plant.") and not c.startswith("plant.tau")]
    assert applied[-2:] == APPLIED
    assert np.array_equal(jacobi[applied].to_numpy(), delayed[applied].to_numpy())
    assert not np.allclose(jacobi[Q].to_numpy(), plain[Q].to_numpy())


def test_delay_applies_the_command_of_d_samples_earlier(cosim):
    P = pi_pbc.Parameters()
    d = 3
    t = cosim(recording_inputs(scenario("PiPbc", h_c=0.002, h_p=0.002, stop=0.4, delay_steps=d))).table
    y_cols = Q + ["plant.dq_l1", "plant.dq_l2", "plant.dq_m1", "plant.dq_m2"]
    u0 = pi_pbc.control(P, [], list(t[y_cols].iloc[0]))
    for k in range(0, 150):
        source = max(k - d, 0) if k >= d else 0
        expected = pi_pbc.control(P, [], list(t[y_cols].iloc[source])) if k >= d else u0
        assert list(t[APPLIED].iloc[k]) == pytest.approx(expected, rel=1e-13)
        assert list(t[U].iloc[k]) == pytest.approx(pi_pbc.control(P, [], list(t[y_cols].iloc[k])), rel=1e-13)


def test_multirate_grid_has_no_drift_and_holds_the_command(cosim):
    t = cosim(scenario(h_c=0.005, h_p=0.001, stop=1.0)).table
    assert len(t) == 1001
    assert np.array_equal(t.time.to_numpy(), 0.0 + np.arange(1001) * 0.001)
    u = t[U].to_numpy()
    blocks = u[:1000].reshape(200, 5, 2)
    assert np.all(blocks == blocks[:, :1, :])  # constant within each controller step
    assert np.any(blocks[1:, 0] != blocks[:-1, 0])


def test_last_controller_step_is_shortened_to_the_stop_time(cosim):
    t = cosim(scenario(h_c=0.3, h_p=0.001, stop=1.0)).table
    assert t.time.iloc[-1] == pytest.approx(1.0) and len(t) == 1001
    changes = t.time[np.r_[True, np.any(np.diff(t[U].to_numpy(), axis=0) != 0, axis=1)]]
    assert list(np.round(changes, 9)) == [0.0, 0.3, 0.6, 0.9, 1.0]


def test_a_run_goes_from_start_time_to_stop_time(cosim):
    """stop_time is the end time as in FMI: rows from start_time to stop_time, samples at start + k h_c."""
    raw = scenario(h_c=0.005, h_p=0.001, stop=1.5)
    shifted = cosim(dict(raw, start_time=1.0)).table
    assert len(shifted) == 501 and shifted.time.iloc[0] == 1.0 and shifted.time.iloc[-1] == pytest.approx(1.5)
    assert np.allclose(shifted.time.to_numpy(), 1.0 + np.arange(501) * 0.001, rtol=0, atol=1e-12)
    samples = shifted.time[np.r_[True, np.any(np.diff(shifted[U].to_numpy(), axis=0) != 0, axis=1)]]
    assert np.allclose(samples.to_numpy(), 1.0 + np.arange(101) * 0.005, rtol=0, atol=1e-12)
    # the loop is time-invariant: the same motion as from 0, up to the rounding of the step times
    plain = cosim(dict(raw, stop_time=0.5)).table
    assert np.allclose(shifted[Q].to_numpy(), plain[Q].to_numpy(), rtol=0, atol=1e-12)


# time, the plant's outputs and SatPbc's outputs: the columns of a run's table
COLUMNS = 1 + len(flexjoint.OUTPUTS) + len(MODELS["SatPbc"].output_signals)


@pytest.mark.parametrize("raw, message", [
    (scenario(stop=1e9), f"1000000000001 rows x {COLUMNS} columns x 8 bytes = "
                         f"{1000000000001 * COLUMNS * 8 / 2**40:.4g} TiB, more than master.max_result_bytes = 4 GiB"),
    (scenario(stop=1.0, max_result_bytes=1000), f"1001 rows x {COLUMNS} columns x 8 bytes = "
                                                f"{1001 * COLUMNS * 8 / 2**10:.4g} KiB, more than "
                                                f"master.max_result_bytes = 1000 B"),
])
def test_a_run_whose_results_exceed_the_limit_is_refused_before_it_starts(cosim, raw, message):
    from orchestrator.cosim.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=re.escape(f"test.toml: stop_time: the results would take {message}")):
        cosim(raw)


def test_result_files_get_the_permissions_of_the_figures(cosim, tmp_path):
    """0666 less the umask, as open() creates files, not mkstemp's 0600."""
    csv = results.write(cosim(scenario(stop=0.1)), tmp_path)
    umask = os.umask(0)
    os.umask(umask)
    for path in (csv, csv.with_suffix(".json")):
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_result_json_is_strict_and_lists_the_non_finite_values(cosim, tmp_path):
    res = cosim(scenario(stop=0.1))
    res.info["metrics"] = {"settling_time_l1": math.nan, "ratio": math.inf, "iae_l1": 0.5}
    csv = results.write(res, tmp_path)

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    meta = json.loads(csv.with_suffix(".json").read_text(), parse_constant=refuse)
    assert meta["metrics"] == {"settling_time_l1": None, "ratio": None, "iae_l1": 0.5}
    assert meta["non_finite"] == {"metrics.settling_time_l1": "nan", "metrics.ratio": "inf"}
    assert "non_finite" not in results.read(csv).info


def test_divergence_stops_the_run_and_keeps_labelled_results(cosim, tmp_path):
    res = cosim(scenario(h_c=0.001, stop=5.0, divergence_limit=1.05))
    assert res.diverged and "> 1.05 rad" in res.reason
    assert res.table.time.iloc[-1] == pytest.approx(res.diverged_at)
    angles = res.table[Q].abs()
    assert angles.iloc[-1].max() > 1.05 >= angles.iloc[:-1].max().max()
    assert res.status.startswith("diverged at t = ")
    back = results.read(results.write(res, tmp_path))
    assert back.diverged and back.diverged_at == res.diverged_at and back.reason == res.reason


def test_csv_round_trip_preserves_the_data_exactly(cosim, tmp_path):
    res = cosim(scenario("SatIntPbc", h_c=0.004, stop=0.5))
    assert list(res.table.columns[:3]) == ["time", "plant.q_l1", "plant.q_l2"]
    assert "controller.sigma2" in res.table and "controller.H_c" in res.table
    back = results.read(results.write(res, tmp_path))
    assert back.table.equals(res.table)
    assert not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("with_nan", [False, True])
def test_the_csv_is_what_pandas_writes_byte_for_byte(with_nan):
    """The fast writer against pandas' own: random bit patterns, subnormals, -0.0, infinities, quoted names."""
    import io

    import pandas as pd

    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**63, size=40000, dtype=np.int64).view(np.float64)
    special = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e16, 1e-5, 0.003,
               0.30000000000000004, np.inf, -np.inf] + [np.nan] * with_nan
    values = np.concatenate([bits[np.isfinite(bits)], special, rng.normal(size=999) * 1e-8])
    table = pd.DataFrame(values[: len(values) // 4 * 4].reshape(-1, 4), columns=["time", "a,b", 'c"d', "plant.q_l1"])
    mixed = table.head(5).assign(count=np.arange(5), single=np.float32(0.1))  # through pandas itself
    for frame in (table, mixed):
        ours, theirs = io.StringIO(), io.StringIO()
        results._write_csv(frame, ours, chunk=1000)
        frame.to_csv(theirs, index=False)
        assert ours.getvalue() == theirs.getvalue()


def test_explicit_connections_match_the_by_name_default(cosim):
    raw = scenario(h_c=0.002, stop=0.5)
    by_name = cosim(raw).table
    raw["connections"] = [{"from": f"plant.{n}", "to": f"controller.{n}"} for n in ("q_l1", "q_l2", "q_m1", "q_m2")]
    raw["connections"] += [{"from": f"controller.i_m{i}", "to": f"plant.i_m{i}"} for i in (1, 2)]
    assert cosim(raw).table.equals(by_name)
    crossed = dict(raw, connections=raw["connections"][:4] + [
        {"from": "controller.i_m1", "to": "plant.i_m2"}, {"from": "controller.i_m2", "to": "plant.i_m1"}])
    assert not cosim(crossed).table.equals(by_name)


@pytest.mark.parametrize("connections, message", [
    ([{"from": "plant.q_l9", "to": "controller.q_l1"}],
     "connections[0]: plant.q_l9 -> controller.q_l1: plant.q_l9: FlexJointPlant.fmu has no such variable"),
    ([{"from": "plant.i_m1", "to": "controller.q_l1"}], "connections[0]: plant.i_m1 -> controller.q_l1: "
                                                        "plant.i_m1 is input, not an output"),
    ([{"from": "plant.q_l1", "to": "controller.q_l1"}], "controller input 'q_l2' is not connected"),
    ([{"from": "plant.q_l1", "to": "plant.i_m1"}], "connects plant to itself"),
])
def test_bad_connections_are_named(cosim, connections, message):
    from orchestrator.cosim.scenario import ScenarioError

    raw = dict(scenario(stop=0.1), connections=connections)
    with pytest.raises(ScenarioError, match=re.escape(message)):
        cosim(raw)


def test_a_runaway_controller_ends_the_run_naming_the_variable_and_the_time(cosim):
    """Euler observer at 50 ms: x_cm explodes (it reached 7.7e286 and then NaN before this check existed)."""
    from fmus.controller.sat_pbc import Parameters
    from orchestrator.cosim import metrics

    raw = scenario(h_c=0.05, stop=40.0, params={"observer_method": "euler"})
    res = cosim(raw)
    assert res.diverged and res.reason.startswith("|controller.x_cm") and res.reason.endswith(" rad > master.state_limit = 100 rad")
    assert res.table.time.iloc[-1] == res.diverged_at < 40.0
    states = res.table[["controller.x_cm1", "controller.x_cm2"]].to_numpy()
    assert np.abs(states[:-1]).max() <= 100.0 < np.abs(states[-1]).max()  # stopped at the first sample beyond
    assert metrics.compute(res, [-1.0, 1.0])["converging"] is False
    P = Parameters()
    assert 0.05 > 2.0 / (P.R_cm1 * (P.alpha_m1 * P.beta_m1 + P.K_c1))  # beyond x_cm's Euler limit: predicted unstable
