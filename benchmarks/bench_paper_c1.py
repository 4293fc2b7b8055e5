"""Benchmark of paper_c1 (20 s, plant and controller at 1 ms), measured in one run.

Prints the wall time of
1. ``flexcosim run scenarios/paper_c1.toml`` (the whole command, and its master loop alone);
2. the same equations stepped in-process without FMI, with the same sampling (the Python floor);
3. the monolithic scipy reference (DOP853, rtol 1e-11);
4. libcosim (libcosimpy) running the exported OSP system at the same steps (its Jacobi algorithm);
and the ratios between them.

Usage: python benchmarks/bench_paper_c1.py
"""
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmus.controller import sat_pbc
from fmus.numerics import dopri5_integrate, rk4_integrate
from fmus.plant import flexjoint
from orchestrator.analysis.reference import simulate
from orchestrator.cosim.resolve import resolve
from orchestrator.cosim.scenario import load

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_c1.toml"


def cli_run():
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, "-m", "orchestrator.cli", "build"], cwd=ROOT, check=True,
                       capture_output=True)  # so that the timed command does not build
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(SCENARIO), "--out", out], cwd=ROOT,
                       check=True, capture_output=True)
        total = time.perf_counter() - started
        loop = json.loads((Path(out) / "paper_c1.json").read_text())["wall_time"]
    return total, loop


def in_process(resolved):
    """Gauss-Seidel at 1 ms on the plain equation functions: no FMI, no ctypes."""
    scenario = resolved.scenario
    P, law_P = resolved.plant_parameters, resolved.law_parameters
    h, steps = scenario.controller.step, int(round(scenario.stop_time / scenario.controller.step))
    x, x_c, h_next = [0.0] * 8, [0.0] * 4, h
    started = time.perf_counter()
    for _ in range(steps):
        y = x[:4]
        tau = flexjoint.motor_torque(P, *sat_pbc.control(law_P, x_c, y))
        x, h_next = dopri5_integrate(lambda z: flexjoint.derivatives(P, z, tau), x, h, 1e-10, 1e-12, h_next)
        x_c = rk4_integrate(lambda z: sat_pbc.state_derivative(law_P, z, y), x_c, h, 1e-3)
    return time.perf_counter() - started


def libcosim(resolved):
    from orchestrator.interop import export, osp_run

    scenario = resolved.scenario
    with tempfile.TemporaryDirectory() as out:
        xml = export.osp(resolved, out, ROOT / "build" / "fmus")
        started = time.perf_counter()
        osp_run.run(xml, scenario.stop_time, scenario.base_step, {"plant": ["q_l1", "q_l2", "q_m1", "q_m2"]})
        return time.perf_counter() - started


def reference(resolved):
    started = time.perf_counter()
    simulate(sat_pbc, resolved.law_parameters, resolved.plant_parameters, resolved.scenario.stop_time,
             output_step=1e-3)
    return time.perf_counter() - started


def main():
    resolved = resolve(load(SCENARIO))
    scenario = resolved.scenario
    total, loop = cli_run()
    floor = in_process(resolved)
    ref = reference(resolved)
    cosim = libcosim(resolved)
    rows = [("flexcosim run (whole command)", total), ("flexcosim master loop (FMI, fmpy)", loop),
            ("equations in-process, no FMI", floor), ("monolithic scipy reference", ref),
            ("libcosimpy, exported OSP system", cosim)]
    print(f"paper_c1: {scenario.stop_time:g} s at plant {scenario.plant.step * 1e3:g} ms / "
          f"controller {scenario.controller.step * 1e3:g} ms")
    for name, seconds in rows:
        print(f"  {name:36s} {seconds:8.3f} s   {seconds / floor:6.2f} x floor   {seconds / ref:6.2f} x reference")
    steps = scenario.stop_time / scenario.plant.step
    print(f"  per plant step: master loop {loop / steps * 1e6:.1f} us, floor {floor / steps * 1e6:.1f} us")


if __name__ == "__main__":
    main()
