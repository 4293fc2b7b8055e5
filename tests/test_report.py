"""report.md's prose: every number in it comes from the tables and facts it is given."""
import math
import re
from types import SimpleNamespace

import pandas as pd
import pytest

from orchestrator.presentation import report as paper_report
from orchestrator.studies import paper
from orchestrator.studies import step_study as study

#: Numbers the prose used to state as text, whatever the runs and the analysis found.
OLD_PROSE = ("14.8 ms", "44 ms", "0.34 s", "0.61 s", "-0.043/s", "23 s", "8.4 N m s/rad", "(-1, 1)", "20 s",
             "1 ms", "0.75", "0.1 ms to 2 s", "1.1 x", "= 2 and")


#: Law parameters whose smallest own Euler limit is x_cm1's: 2 / (20 (0.5 * 2 + 4)) = 20 ms
#: (x_cl2 has none: alpha_l2 = 0).
X_CM_LIMITS = SimpleNamespace(R_cl1=10.0, alpha_l1=0.5, beta_l1=2.0, R_cl2=10.0, alpha_l2=0.0, beta_l2=1.0,
                              R_cm1=20.0, alpha_m1=0.5, beta_m1=2.0, K_c1=4.0,
                              R_cm2=1.0, alpha_m2=1.0, beta_m2=1.0, K_c2=1.0)
#: Prop. 3's gains: x_cl1's 2 / (25 * 0.6 * 3) = 44.4 ms is the smallest (x_cm1 22.9 s, sigma 2 s).
X_CL_LIMITS = SimpleNamespace(R_cl1=25.0, alpha_l1=0.6, beta_l1=3.0, R_cl2=40.0, alpha_l2=0.3, beta_l2=1.0,
                              R_cm1=0.25, alpha_m1=0.25, beta_m1=1.0, K_c1=0.1,
                              R_cm2=0.25, alpha_m2=0.6, beta_m2=1.0, K_c2=0.1, K_sigma1=1.0, K_sigma2=0.5)


def _setup(**changes):
    return {"set_point": (-0.6, 0.35), "initial_state": (0.0,) * 8, "stop_time": 7.5, "plant_step": 0.0005,
            "controller_step": 0.0025, "fmi_version": 3, "algorithm": "jacobi", "delay_steps": 2,
            "k_tau": (0.9, 1.1), "i_max": (1.7, 2.3), "D_m1": 3.21, **changes}


def _inputs():
    experiments = pd.DataFrame([
        dict(run="paper_c1", controller="SatPbc", status="completed", final_error_l1=0.317, final_error_l2=0.00071,
             settling_time_l1=math.nan, settling_time_l2=3.3, converging=True),
        dict(run="paper_c2", controller="SatPbc", status="completed", final_error_l1=-0.529,
             final_error_l2=-0.00093, settling_time_l1=6.25, settling_time_l2=4.4, converging=True),
        dict(run="paper_int", controller="SatIntPbc", status="completed", final_error_l1=0.97, final_error_l2=0.4,
             settling_time_l1=math.nan, settling_time_l2=math.nan, converging=True),
        dict(run="pi_pbc", controller="PiPbc", status="completed", final_error_l1=0.8, final_error_l2=0.6,
             settling_time_l1=math.nan, settling_time_l2=math.nan, converging=True),
    ])
    analyses = pd.DataFrame([
        dict(run=run, observer_method=method, slowest_eigenvalue=slowest, max_stable_step=limit)
        for run, method, slowest, limit in [("paper_c1", "euler", -0.0217, 0.0201), ("paper_c1", "rk4", -0.0217, 0.271),
                                            ("paper_int", "euler", -0.05, 0.0377), ("paper_int", "rk4", -0.05, None),
                                            ("pi_pbc", "-", -0.31, 0.0291)]])
    compared = pd.DataFrame([
        dict(run=f"s-00{i}", controller="SatPbc", observer_method="euler", step=step, spectral_radius=radius,
             predicted_stable=radius < 1, converging=radius < 1, activity_ratio=ratio, max_stable_step=0.0123)
        for i, (step, radius, ratio) in enumerate([(0.003, 0.999957, 0.1), (0.007, 1.2, 0.9)])])
    compared["agree"] = compared["predicted_stable"] == compared["converging"]
    probes = pd.DataFrame([dict(controller="SatPbc", observer_method="rk4", step=0.4, spectral_radius=1.1,
                                predicted_stable=False, converging=False, activity_ratio=0.9, agree=True)])
    facts = dict(setup={run: _setup() for run in ("paper_c1", "paper_c2", "paper_int")}
                 | {"pi_pbc": _setup(stop_time=12.5)},
                 euler_limits={"paper_c1": paper._euler_limits(X_CM_LIMITS),
                               "paper_int": paper._euler_limits(X_CL_LIMITS)},
                 converging_ratio=0.62,
                 scan=(0.0002, 3.5), probe_factor=1.37,
                 engines={"step_study": dict(name="batch", why="asked for (--engine batch)", crosscheck=dict(
                     runs=[dict(name="s-000"), dict(name="s-001")], largest_difference_rad=2.5e-17,
                     tolerance_rad=1e-8, agree=True))})
    return experiments, analyses, compared, study.limits(compared), probes, facts


def _prose(report):
    return "\n".join(line for line in report.splitlines() if not line.startswith("|"))


def test_the_prose_states_the_values_it_is_given():
    prose = " ".join(_prose(paper_report._report(*_inputs())).split())  # one line: phrases may wrap anywhere
    for text in [
        "FMI 3.0 co-simulation, jacobi with delay_steps = 2",
        "q* = (-0.6, 0.35) rad, zero initial state",
        "plant step 0.5 ms, controller step 2.5 ms",
        "k_tau = (0.9, 1.1) N m/A and amplifier limits i_max = (1.7, 2.3) A",
        "runs of 7.5 s (paper_c1); 7.5 s (paper_c2); 7.5 s (paper_int); 12.5 s (pi_pbc)",  # not shared: per run
        "D_m1 = 3.2 N m s/rad",
        "slowest closed-loop mode is -0.022/s, a time constant of 46.1 s",
        # only the Prop. 2 (SatPbc) runs count: paper_int's larger errors do not
        "After 7.5 s, link 1 has settled in 1 of the 2 Prop. 2 cases (|final error| up to 0.53 rad); link 2 has"
        " settled in both (|final error| up to 0.00093 rad).",
        "Overshoot is in % of the step |q* - q_l(0)|; settling time in s,",
        "on a log scan from 0.2 ms to 3.5 s",
        "Controller steps from 3 ms to 7 ms",
        "below 0.62 of the first half's",
        "probes the window at 1.37 x max_stable_step",
        "agree on 2 of 2 swept runs, on every limit and on every probe: **yes**",
        "Its analysed limit is 20.1 ms for C1 and 37.7 ms for Prop. 3",
        "For C1, the smallest of these is x_cm1's, h = 2 / (R_cm1 (alpha_m1 beta_m1 + K_c1)) = 20 ms"
        " (others: x_cl1 200 ms, x_cm2 1 s), beside the analysed max_stable_step of 20.1 ms: they agree to 1 %.",
        "For Prop. 3, the smallest of these is x_cl1's, h = 2 / (R_cl1 alpha_l1 beta_l1) = 44.4 ms"
        " (others: x_cl2 167 ms, x_cm1 22.9 s, x_cm2 11.4 s, sigma1 2 s, sigma2 4 s), beside the analysed"
        " max_stable_step of 37.7 ms: they do not agree to 1 % (they differ by 17.9 %).",
        "the limits are 271 ms (C1) and beyond the scan (3.5 s) (Prop. 3)",
        "The 2 runs ran on the batch engine (asked for (--engine batch)). 2 of them (s-000, s-001) also ran as FMU"
        " co-simulations: their largest difference of any plant angle over the whole run is 2.5e-17 rad"
        " (tolerance 1e-08 rad), and they agree.",
    ]:
        assert text in prose
    report = paper_report._report(*_inputs())  # the study grid is a table: not in the prose
    assert "| converges (ρ = 0.99996) |" in report and "| does not (ρ = 1.200) |" in report
    assert "ρ = 1.000" not in report
    for old in OLD_PROSE:
        assert not re.search(rf"(?<![\d.]){re.escape(old)}(?!\d)", prose), old


def test_the_engine_text_says_which_engine_ran_and_why():
    assert paper_report.engine_text(dict(name="fmu", why="asked for (--engine fmu)"), 56) == \
        "The 56 runs ran on the fmu engine (asked for (--engine fmu))."
    record = dict(name="batch", why="w", crosscheck=dict(runs=[dict(name="a")], largest_difference_rad=0.25,
                                                         tolerance_rad=1e-8, agree=False))
    assert paper_report.engine_text(record, 3).endswith("is 0.25 rad (tolerance 1e-08 rad), and they DISAGREE.")


def test_the_verdict_follows_the_comparison():
    experiments, analyses, compared, bounds, probes, facts = _inputs()
    compared.loc[1, "converging"] = True  # observed converging where the radius is above 1
    compared["agree"] = compared["predicted_stable"] == compared["converging"]
    report = paper_report._report(experiments, analyses, compared, study.limits(compared), probes.iloc[:0], facts)
    assert "agree on 1 of 2 swept runs,\non every limit: **NO**" in report
    assert "No unstable window lies between grid points." in report


def test_each_observer_state_has_its_own_euler_limit():
    assert paper._euler_limits(X_CM_LIMITS) == [
        ("x_cl1", "2 / (R_cl1 alpha_l1 beta_l1)", pytest.approx(0.2)),  # x_cl2: alpha_l2 = 0, no diagonal term
        ("x_cm1", "2 / (R_cm1 (alpha_m1 beta_m1 + K_c1))", pytest.approx(0.02)),
        ("x_cm2", "2 / (R_cm2 (alpha_m2 beta_m2 + K_c2))", pytest.approx(1.0))]
    states = {state: value for state, _, value in paper._euler_limits(X_CL_LIMITS)}
    assert states == pytest.approx({"x_cl1": 2 / 45, "x_cl2": 2 / 12, "x_cm1": 2 / 0.0875, "x_cm2": 2 / 0.175,
                                    "sigma1": 2.0, "sigma2": 4.0})


def test_the_euler_text_names_the_smallest_limit_and_compares_it():
    assert paper_report._euler_text("C1", paper._euler_limits(X_CM_LIMITS), 0.5).startswith(
        "For C1, the smallest of these is x_cm1's, h = 2 / (R_cm1 (alpha_m1 beta_m1 + K_c1)) = 20 ms")
    text = paper_report._euler_text("Prop. 3", paper._euler_limits(X_CL_LIMITS), 0.0445)
    assert "x_cl1's, h = 2 / (R_cl1 alpha_l1 beta_l1) = 44.4 ms" in text
    assert text.endswith("max_stable_step of 44.5 ms: they agree to 1 %.")
    assert "differ by 2.48 %" in paper_report._euler_text("Prop. 3", paper._euler_limits(X_CL_LIMITS), 0.04337)
    assert paper_report._euler_text("C1", paper._euler_limits(X_CM_LIMITS), math.nan).endswith(
        "no finite value: nothing to compare.")


@pytest.mark.parametrize("radius, text", [(0.999957, "0.99996"), (0.9996, "0.9996"), (0.5, "0.500"), (1.0, "1.000"),
                                          (1.00004, "1.000"), (1.2345, "1.234"), (0.9999999, "0.9999999"),
                                          (1 - 2 ** -53, repr(1 - 2 ** -53))])
def test_the_radius_is_printed_on_its_side_of_1(radius, text):
    assert paper_report._radius(radius) == text
    assert (float(text) < 1) == (radius < 1)


def _cases(settled_l1, settled_l2, n=3):
    return pd.DataFrame(dict(settling_time_l1=[1.0] * settled_l1 + [math.nan] * (n - settled_l1),
                             settling_time_l2=[2.0] * settled_l2 + [math.nan] * (n - settled_l2),
                             final_error_l1=[0.1, -0.46, 0.2][:n], final_error_l2=[0.0001, 0.00033, -0.0002][:n]))


@pytest.mark.parametrize("l1, l2, sentence", [
    (0, 3, "After 20 s, link 1 has not settled in any of the 3 Prop. 2 cases (|final error| up to 0.46 rad);"
           " link 2 has settled in all 3 (|final error| up to 0.00033 rad)."),
    (1, 0, "After 20 s, link 1 has settled in 1 of the 3 Prop. 2 cases (|final error| up to 0.46 rad);"
           " link 2 has not settled in any of the 3 (|final error| up to 0.00033 rad)."),
    (3, 2, "After 20 s, link 1 has settled in all 3 Prop. 2 cases (|final error| up to 0.46 rad);"
           " link 2 has settled in 2 of the 3 (|final error| up to 0.00033 rad)."),
])
def test_the_settling_sentence_counts_the_cases(l1, l2, sentence):
    assert paper_report._settled(_cases(l1, l2), "20 s") == sentence


def test_the_settling_sentence_with_one_two_or_no_cases():
    assert paper_report._settled(_cases(0, 1, n=1), "20 s") == (
        "After 20 s, link 1 has not settled in the one Prop. 2 case (|final error| up to 0.1 rad);"
        " link 2 has settled in the one Prop. 2 case (|final error| up to 0.0001 rad).")
    assert paper_report._settled(_cases(0, 2, n=2), None).startswith(
        "By the end of each run, link 1 has not settled in either of the 2 Prop. 2 cases")
    assert paper_report._settled(_cases(0, 0, n=0), "20 s") == "No Prop. 2 case ran."
