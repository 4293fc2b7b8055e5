"""report.md's prose: every number in it comes from the tables and facts it is given."""
import math
import re

import pandas as pd

from orchestrator.experiments import paper, study

#: Numbers the prose used to state as text, whatever the runs and the analysis found.
OLD_PROSE = ("14.8 ms", "44 ms", "0.34 s", "0.61 s", "-0.043/s", "23 s", "8.4 N m s/rad", "(-1, 1)", "20 s",
             "1 ms", "0.75", "0.1 ms to 2 s", "1.1 x", "= 2 and")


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
        for run, method, slowest, limit in [("paper_c1", "euler", -0.0217, 0.0123), ("paper_c1", "rk4", -0.0217, 0.271),
                                            ("paper_int", "euler", -0.05, 0.0377), ("paper_int", "rk4", -0.05, None),
                                            ("pi_pbc", "-", -0.31, 0.0291)]])
    compared = pd.DataFrame([
        dict(run=f"s-00{i}", controller="SatPbc", observer_method="euler", step=step, spectral_radius=radius,
             predicted_stable=radius < 1, converging=radius < 1, activity_ratio=ratio, max_stable_step=0.0123)
        for i, (step, radius, ratio) in enumerate([(0.003, 0.99, 0.1), (0.007, 1.2, 0.9)])])
    compared["agree"] = compared["predicted_stable"] == compared["converging"]
    probes = pd.DataFrame([dict(controller="SatPbc", observer_method="rk4", step=0.4, spectral_radius=1.1,
                                predicted_stable=False, converging=False, activity_ratio=0.9, agree=True)])
    facts = dict(setup={run: _setup() for run in ("paper_c1", "paper_c2", "paper_int")}
                 | {"pi_pbc": _setup(stop_time=12.5)},
                 R_cm1={"paper_c1": 31.5, "paper_int": 0.47}, x_cm_euler_limit=0.0191, converging_ratio=0.62,
                 scan=(0.0002, 3.5), probe_factor=1.37)
    return experiments, analyses, compared, study.limits(compared), probes, facts


def _prose(report):
    return "\n".join(line for line in report.splitlines() if not line.startswith("|"))


def test_the_prose_states_the_values_it_is_given():
    prose = " ".join(_prose(paper._report(*_inputs())).split())  # one line: phrases may wrap anywhere
    for text in [
        "FMI 3.0 co-simulation, jacobi with delay_steps = 2",
        "q* = (-0.6, 0.35) rad, zero initial state",
        "plant step 0.5 ms, controller step 2.5 ms",
        "k_tau = (0.9, 1.1) N m/A and amplifier limits i_max = (1.7, 2.3) A",
        "runs of 7.5 s (paper_c1); 7.5 s (paper_c2); 7.5 s (paper_int); 12.5 s (pi_pbc)",  # not shared: per run
        "D_m1 = 3.2 N m s/rad",
        "slowest closed-loop mode is -0.022/s, a time constant of 46.1 s",
        # only the Prop. 2 (SatPbc) runs count: paper_int's larger errors do not
        "of the 2 Prop. 2 cases, link 1 has settled (a finite settling time) in 1, with |final error| up to 0.53 rad,"
        " link 2 in 2, with |final error| up to 0.00093 rad",
        "on a log scan from 0.2 ms to 3.5 s",
        "Controller steps from 3 ms to 7 ms",
        "below 0.62 of the first half's",
        "probes the window at 1.37 x max_stable_step",
        "agree on 2 of 2 swept runs, on every limit and on every probe: **yes**",
        "Its analysed limit is 12.3 ms for C1",
        "h = 2 / (R_cm1 (alpha_m1 beta_m1 + K_c1)) = 19.1 ms",
        "R_cm1 = 0.47 rad/(A s), against C1's 31.5) it is 37.7 ms",
        "the limits are 271 ms (C1) and beyond the scan (3.5 s) (Prop. 3)",
    ]:
        assert text in prose
    for old in OLD_PROSE:
        assert not re.search(rf"(?<![\d.]){re.escape(old)}(?!\d)", prose), old


def test_the_verdict_follows_the_comparison():
    experiments, analyses, compared, bounds, probes, facts = _inputs()
    compared.loc[1, "converging"] = True  # observed converging where the radius is above 1
    compared["agree"] = compared["predicted_stable"] == compared["converging"]
    report = paper._report(experiments, analyses, compared, study.limits(compared), probes.iloc[:0], facts)
    assert "agree on 1 of 2 swept runs,\non every limit: **NO**" in report
    assert "No unstable window lies between grid points." in report
