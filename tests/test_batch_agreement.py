"""The batch engine against the FMU co-simulation, run by run: every recorded column, the status and the metrics.

Each family draws its runs' parameters, initial values, set points, steps and
timing from a seeded generator, so that the runs of one batch differ in every
number the batch lets them differ in. The FMUs' figure is the reference: the
largest |difference| of any position must be at most 1e-8 rad (issue 18); the
batch evaluates the FMUs' own functions, and what is measured is 0.
"""
import math

import numpy as np
import pytest

from orchestrator.batch import runs as batch_runs
from orchestrator.cosim import runs
from orchestrator.cosim.resolve import resolve
from orchestrator.cosim.scenario import load, validate
from orchestrator.studies import montecarlo

from helpers import ROOT

#: Short runs: the FMU side costs about 0.1 s each.
STOP = 0.25
#: The largest difference of a position [rad] that counts as agreement (issue 18).
TOLERANCE = 1e-8


def _set_points(rng, small=False):
    """Set points far from the start, or within the friction's reach (a motor sticks and breaks away)."""
    scale = 0.03 if small else 1.2
    return [f"controller.parameters.q_ref{j}={float(rng.uniform(-scale, scale))!r}" for j in (1, 2)]


def _start(rng):
    return [f"plant.parameters.q_l{j}_0={float(rng.uniform(-0.05, 0.05))!r}" for j in (1, 2)]


def _ends_early(k):
    """Every seventh run stops as a runaway once an observer state passes 0.5 rad: both engines stop it at one row."""
    return ["master.state_limit=0.5"] if k % 7 == 3 else []


def _hardware(rng, k):
    F_s = rng.uniform(0.05, 0.2, 2)
    return ([f"plant.parameters.F_s{j + 1}={float(F_s[j])!r}" for j in range(2)]
            + [f"plant.parameters.F_c{j + 1}={float(F_s[j] * rng.uniform(0.5, 1.0))!r}" for j in range(2)]
            + [f"encoder.parameters.offset_q_l{j}={float(rng.uniform(-2e-3, 2e-3))!r}" for j in (1, 2)]
            + [f"encoder.parameters.noise_std_q_m1={float(rng.uniform(0.0, 1e-3))!r}", f"encoder.parameters.seed={k}",
               f"encoder.parameters.counts_q_m2={int(rng.choice([1024, 4096, 16384]))}"]
            + _set_points(rng, small=k % 2 == 0 and not _ends_early(k)) + _start(rng) + _ends_early(k))


def _timing(rng, k):
    delay = rng.uniform(0.0, 0.5)
    return ([f"controller.timing.computation_delay={float(delay)!r}", f"controller.timing.jitter={float(rng.uniform(0, 0.4))!r}",
             f"controller.timing.drop_probability={float(rng.uniform(0.0, 0.1))!r}", f"controller.timing.seed={k}",
             f"controller.step={[0.001, 0.002, 0.004][k % 3]}", f"master.delay_steps={k % 2}",
             f"master.algorithm={['gauss-seidel', 'jacobi'][k // 2 % 2]!r}"]
            + _set_points(rng) + _start(rng) + _ends_early(k))


def _paper_int(rng, k):
    return ([f"controller.parameters.{g}{j}={float(rng.uniform(*span))!r}" for j in (1, 2)
             for g, span in (("K_c", (2.0, 8.0)), ("R_cl", (10.0, 40.0)), ("R_cm", (10.0, 40.0)))]
            + [f"controller.parameters.observer_method={['euler', 'rk4'][k % 2]!r}",
               f"controller.parameters.max_step={[1e-3, 5e-4, 2.5e-4][k % 3]}",
               f"controller.step={[0.001, 0.002, 0.004][k // 2 % 3]}"]
            + _set_points(rng) + _start(rng))


def _pi_pbc(rng, k):
    return ([f"controller.parameters.{g}{j}={float(rng.uniform(*span))!r}" for j in (1, 2)
             for g, span in (("K_Pm", (0.3, 1.5)), ("K_I", (0.5, 4.0)))]
            + [f"controller.parameters.velocity_source={['measured', 'difference', 'filtered'][k % 3]!r}",
               f"controller.parameters.tau_v={float(rng.uniform(0.002, 0.01))!r}",
               f"controller.step={[0.001, 0.002][k // 3 % 2]}"]
            + _set_points(rng) + _start(rng))


#: family -> (scenarios, runs, their draw); the runs cycle through the scenarios.
FAMILIES = {
    "mc_c1": (("mc_c1",), 50, None),  # the study's own samples
    "hardware": (("hw_c1", "hw_c2", "hw_c3", "hw_int", "hw_pi"), 20, _hardware),
    "enc timing": (("enc_c1", "enc_c2", "enc_c3", "enc_int", "enc_pi"), 20, _timing),
    "paper_int": (("paper_int",), 20, _paper_int),
    "pi_pbc": (("pi_pbc",), 20, _pi_pbc),
}


def _points(family, tmp_path):
    names, count, draw = FAMILIES[family]
    if draw is None:
        planned = montecarlo.plan(load(ROOT / "scenarios" / f"{names[0]}.toml", [f"stop_time={STOP}"]), tmp_path,
                                  samples=count + 10)
        specs = [planned.spec(s) for s in planned.samples if not s.rejected][:count]  # the rejected do not run
        return [resolve(validate(spec.raw, spec.source)) for spec in specs]
    rng = np.random.default_rng(18)
    points = []
    for k in range(count):
        name = names[k % len(names)]
        overrides = [f"stop_time={STOP}", f"name='{name}-{k}'", *draw(rng, k)]
        points.append(resolve(load(ROOT / "scenarios" / f"{name}.toml", overrides)))
    return points


def _on_the_batch_engine(points):
    """Every point's Results, its table kept: the points that share a schedule run as one batch."""
    groups = {}
    for k, resolved in enumerate(points):
        groups.setdefault(batch_runs.schedule_key(resolved), []).append(k)
    out = [None] * len(points)
    for members in groups.values():
        done = batch_runs.simulate([points[k] for k in members], tables=range(len(members)))
        for k, res in zip(members, done):
            out[k] = res
    return out, len(groups)


def _same_metrics(batch, fmu):
    assert batch.keys() == fmu.keys()
    for name, value in fmu.items():
        other = batch[name]
        if value is None or other is None or math.isnan(value):  # not reached, or not defined for this run
            assert other is value or (other is not None and value is not None and math.isnan(other)), name
        else:
            assert abs(other - value) <= TOLERANCE * max(1.0, abs(value)), name


@pytest.mark.parametrize("family", list(FAMILIES))
def test_each_run_of_a_batch_is_the_fmu_co_simulation_of_it(family, fmu_dir, tmp_path, capsys):
    points = _points(family, tmp_path)
    assert len(points) == FAMILIES[family][1]
    batch, schedules = _on_the_batch_engine(points)
    largest, ended, stuck = 0.0, set(), 0
    for resolved, b in zip(points, batch):
        f = runs.simulate(resolved, fmu_dir)
        runs.measure(f, resolved)
        assert list(b.table.columns) == list(f.table.columns) and len(b.table) == len(f.table)
        assert b.status == f.status, resolved.scenario.name
        positions = [c for c in f.table.columns if c.split(".")[-1].startswith(("q_l", "q_m"))]
        assert positions
        difference = np.abs(b.table.to_numpy() - f.table.to_numpy())
        assert np.nanmax(difference, initial=0.0) <= TOLERANCE, resolved.scenario.name  # every column, not only q
        assert np.array_equal(np.isnan(b.table.to_numpy()), np.isnan(f.table.to_numpy()))
        largest = max(largest, float(np.nanmax(difference[:, [f.table.columns.get_loc(c) for c in positions]])))
        _same_metrics(b.info["metrics"], f.info["metrics"])
        ended.add("diverged" if f.diverged else "completed")
        rates = [c for c in f.table.columns if c.endswith((".dq_m1", ".dq_m2"))]
        stuck += bool(rates) and bool((f.table[rates].to_numpy()[10:] == 0.0).any())  # a motor held by friction
    if family in ("hardware", "enc timing"):
        assert ended == {"completed", "diverged"}
    if family == "hardware":
        assert stuck >= 5  # the stick decisions are exercised, not only free motion
    with capsys.disabled():
        print(f"\n{family}: {len(points)} runs in {schedules} schedules, largest position difference "
              f"{largest:.3g} rad, endings {sorted(ended)}, {stuck} with a motor stuck")
