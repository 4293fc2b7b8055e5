"""Benchmark of the plant step with motor friction on against off, measured side by side in one run.

paper_c1's loop (SatPbc, case C1, q* = (-1, 1)) for 20 s at 1 ms on the plain equation functions:
each plant step is :func:`fmus.plant.motion.step`, the controller advances in RK4 as its FMU does.
The commands of that loop are then replayed into the FlexJointPlant FMU through fmpy (set 2
inputs, doStep, get 4 outputs). For
1. friction off (the defaults: the plant as published, plain DOPRI5);
2. Coulomb friction F_s = F_c = 0.12 N m on both motors (the paper's 0.12 A with k_tau = 1);
3. Stribeck friction F_s = 0.12, F_c = 0.08 N m, v_s = 0.01 rad/s;
it prints the µs per plant step (the plant's own step on the equations; the whole FMI step), the
ratio of each to friction off, the mode changes between communication points, the steps with a
motor stuck, and the final error q_l - q*.

Usage: python benchmarks/bench_friction.py
"""
import dataclasses
import tempfile
import time
from pathlib import Path

from fmus.controller import sat_pbc
from fmus.numerics import Tolerances, rk4_integrate
from fmus.plant import flexjoint, friction, motion
from orchestrator.cosim.instance import FmuInstance
from orchestrator.cosim.resolve import resolve
from orchestrator.cosim.scenario import load
from orchestrator.fmu.build import build_all

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_c1.toml"
CASES = (
    ("friction off", {}),
    ("Coulomb F_s = F_c = 0.12", dict(F_s1=0.12, F_c1=0.12, F_s2=0.12, F_c2=0.12)),
    ("Stribeck 0.12/0.08, v_s = 0.01", dict(F_s1=0.12, F_c1=0.08, F_s2=0.12, F_c2=0.08, v_s1=0.01, v_s2=0.01)),
)


def closed_loop(P, law_P, h, steps):
    """Gauss-Seidel at step ``h`` on the equations: (plant seconds, commands, mode changes, stuck steps, x)."""
    tol = Tolerances()
    x, x_c, h_next = [0.0] * 8, [0.0] * 4, h
    mode = flexjoint.settled_mode(P, x, (0.0, 0.0), flexjoint.FREE)
    commands, changes, stuck, plant_time = [], 0, 0, 0.0
    for _ in range(steps):
        y = x[:4]
        i_m = sat_pbc.control(law_P, x_c, y)
        commands.append(i_m)
        started = time.perf_counter()
        x, h_next, new = motion.step(P, x, flexjoint.motor_torque(P, *i_m), mode, h, tol, h_next)
        plant_time += time.perf_counter() - started
        changes += sum(a != b for a, b in zip(mode, new))
        stuck += friction.STUCK in new
        mode = new
        x_c = rk4_integrate(lambda z: sat_pbc.state_derivative(law_P, z, y), x_c, h, 1e-3)
    return plant_time, commands, changes, stuck, x


def replay(fmu, parameters, commands, h):
    """The commands into the FMU, one doStep each: (seconds, final angles)."""
    with FmuInstance(fmu, "plant") as plant:
        plant.initialize(parameters)
        names = ["q_l1", "q_l2", "q_m1", "q_m2"]
        started = time.perf_counter()
        for k, i_m in enumerate(commands):
            plant.set(["i_m1", "i_m2"], i_m)
            plant.step(k * h, h)
            q = plant.get(names)
        return time.perf_counter() - started, q


def main():
    resolved = resolve(load(SCENARIO))
    scenario, law_P = resolved.scenario, resolved.law_parameters
    h = scenario.plant.step
    steps = int(round(scenario.stop_time / h))
    with tempfile.TemporaryDirectory() as out:
        fmu = build_all(out)["FlexJointPlant"]
        print(f"paper_c1 loop, {scenario.stop_time:g} s at {h * 1e3:g} ms ({steps} plant steps); us per plant step")
        print(f"  {'case':32s} {'equations':>9s} {'ratio':>6s} {'FMU':>7s} {'ratio':>6s}  mode changes"
              "  stuck steps  q_l - q* [rad]")
        base = None
        for name, friction_parameters in CASES:
            P = dataclasses.replace(resolved.plant_parameters, **friction_parameters)
            seconds, commands, changes, stuck, x = closed_loop(P, law_P, h, steps)
            fmu_seconds, q = replay(fmu, friction_parameters, commands, h)
            assert q == x[:4], "the FMU and the equations part ways"
            per_step, fmu_per_step = seconds / steps * 1e6, fmu_seconds / steps * 1e6
            base = base or (per_step, fmu_per_step)
            error = (x[0] - law_P.q_ref1, x[1] - law_P.q_ref2)
            print(f"  {name:32s} {per_step:9.1f} {per_step / base[0]:6.2f} {fmu_per_step:7.1f}"
                  f" {fmu_per_step / base[1]:6.2f}  {changes:12d}  {stuck:11d}  ({error[0]:+.3f}, {error[1]:+.3f})")


if __name__ == "__main__":
    main()
