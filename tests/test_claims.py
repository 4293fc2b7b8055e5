"""The claims table's tests, on tables whose answers are known, and its verdicts on each side of a bound."""
import math
import re

import numpy as np
import pandas as pd
import pytest

from orchestrator.cosim.results import Results
from orchestrator.presentation.report import claims_markdown
from orchestrator.studies import claims
from orchestrator.cosim.metrics import compute

Q_REF = (-1.0, 1.0)
T = np.linspace(0.0, 20.0, 2001)


def run(e1, e2, u1=None, diverged=False):
    """A run whose link errors are e1(t), e2(t) and whose command i_m1 is u1(t) (default 0)."""
    table = pd.DataFrame({"time": T, "plant.q_l1": Q_REF[0] + e1(T), "plant.q_l2": Q_REF[1] + e2(T),
                          "controller.i_m1": (u1 or (lambda t: 0 * t))(T), "controller.i_m2": 0 * T})
    res = Results("r", table, diverged, 20.0 if diverged else None)
    res.info["metrics"] = compute(res, Q_REF)
    return res


def constant(value):
    return lambda t: value + 0 * t


def test_a_settled_error_is_steady_and_a_decaying_one_is_not():
    frozen = claims.link_errors(run(constant(0.2), constant(0.0)), Q_REF)
    assert frozen == [(pytest.approx(0.2), pytest.approx(0.0, abs=1e-15)), (0.0, 0.0)]
    assert claims.steady_error(frozen)
    decaying = claims.link_errors(run(lambda t: 0.5 * np.exp(-0.05 * t), constant(0.0)), Q_REF)
    e, drift = decaying[0]
    assert e == pytest.approx(0.5 * math.exp(-1.0)) and drift == pytest.approx(0.5 * (math.exp(-0.75) - math.exp(-1)))
    assert not claims.steady_error(decaying)
    assert not claims.steady_error(claims.link_errors(run(constant(0.9 * claims.ERROR_TOL), constant(0.0)), Q_REF))


def test_oscillation_is_the_travel_beyond_the_net_motion():
    # q_l1 - q* = 0.1 sin(2 pi t / 4): five whole periods, each travelling 0.4 rad, net motion 0
    res = run(lambda t: 0.1 * np.sin(2 * np.pi * t / 4.0), lambda t: 0.05 * t)
    assert claims.oscillation(res) == pytest.approx(5 * 0.4, rel=1e-3)


def synthetic(nominal_error, hardware_error, int_factor, pi_chatter):
    """The nine runs: the nominal Prop. 2 cases decay, the hardware ones freeze at their errors."""
    runs = {}
    for case, alpha in claims.ALPHA_L.items():
        wobble = (1.0 - alpha) * 0.3  # less link damping, more oscillation
        osc = lambda t, w=wobble: w * np.sin(3.0 * t) * np.exp(-0.2 * t)  # noqa: E731
        runs[f"paper_{case}"] = run(lambda t, a=alpha: nominal_error * (0.2 + a) * np.exp(-0.03 * t) + osc(t),
                                    constant(0.0))
        runs[f"hw_{case}"] = run(lambda t, a=alpha: hardware_error * (0.2 + a) + osc(t) * np.exp(-t), constant(0.0),
                                 u1=lambda t: 0.01 * np.sin(50 * t) * np.exp(-0.1 * t))  # settling
    runs["paper_int"] = run(lambda t: nominal_error * int_factor * np.exp(-0.03 * t), constant(0.0))
    runs["hw_int"] = run(constant(hardware_error * int_factor), constant(0.0))
    runs["hw_pi"] = run(constant(0.0), constant(0.0), u1=lambda t: pi_chatter * np.sin(50 * t))
    return runs


def verdicts(runs):
    return [(row["nominal"][0], row["hardware"][0]) for row in claims.claims(runs, Q_REF)]


def test_the_verdicts_follow_the_numbers():
    held = verdicts(synthetic(nominal_error=0.5, hardware_error=0.3, int_factor=0.01, pi_chatter=1.0))
    assert held == [("does not hold", "holds"), ("holds", "holds"), ("holds", "holds"), ("not tested", "holds")]
    # Prop. 3 that leaves half of the best Prop. 2 error, and a PI-PBC that chatters no more than the position-only law
    weak = verdicts(synthetic(nominal_error=0.5, hardware_error=0.3, int_factor=0.1, pi_chatter=0.001))
    assert weak[2] == ("partly", "partly") and weak[3] == ("not tested", "partly")


def test_the_table_is_markdown_with_one_row_per_claim():
    text = claims_markdown(claims.claims(synthetic(0.5, 0.3, 0.5, 1.0), Q_REF))
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) == 1 + 4 and all(len(re.findall(r"(?<!\\)\|", line)) == 5 for line in rows)
    assert "sech^2" in text  # Prop. 3 not holding is explained from sigma's law
