"""Benchmark of the FMU hot paths: the bare fmpy Gauss-Seidel loop over the plant and each controller.

Per 1 ms sample: read the 4 angles (PiPbc: and the 4 rates) from FlexJointPlant, set them on the
controller, read its 2 currents, set them on the plant, one doStep of each, one numpy row. The FMUs
are built from this source tree into a temporary folder; the loop of each pair (plant + SatPbc,
SatIntPbc, PiPbc) runs in a fresh process (as a host would load them), ``--repeats`` times in turn,
and the median cost per sample is printed. With ``--against DIR`` the FMUs of another ``fmus``
source tree are built as well and measured alternately with these (this, other; then other, this),
in the same run, so that both see the same load; the median of the ratios of the pairs measured
back to back is printed beside them. On a shared machine only the ratio means much.

``--instructions`` counts, instead of timing, the machine instructions per sample under valgrind's
callgrind: the loop of 5.2 s minus that of 0.2 s (5000 samples), so that start-up drops out, with a
fixed hash seed. A busy machine does not change the count; what is left is the start-up's own spread
(about 2e7 instructions between runs, some 0.7 % of the 5000 samples), so two builds compare to about
1 %. It needs valgrind; each count takes about half a minute, two at a time.

Usage: python benchmarks/bench_fmus.py [--seconds 20] [--repeats 3] [--against /other/checkout/fmus]
                                       [--instructions]
"""
import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ("SatPbc", "SatIntPbc", "PiPbc")
SIGNALS = ("q_l1", "q_l2", "q_m1", "q_m2", "dq_l1", "dq_l2", "dq_m1", "dq_m2")


def bare_loop(fmu_dir, controller, seconds, h=1e-3):
    """The bare loop over ``fmu_dir``'s plant and ``controller``; the cost per sample [us] (the loop alone)."""
    import shutil
    import time

    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def load(path):
        md = read_model_description(path)
        unzipped = extract(path)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=md.modelName)
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        return slave, {v.name: v.valueReference for v in md.modelVariables}, unzipped

    plant, pvr, plant_dir = load(f"{fmu_dir}/FlexJointPlant.fmu")
    ctrl, cvr, ctrl_dir = load(f"{fmu_dir}/{controller}.fmu")
    inputs = [name for name in SIGNALS if name in cvr]
    y_vr, y_cvr = [pvr[n] for n in inputs], [cvr[n] for n in inputs]
    u_cvr, u_vr = [cvr["i_m1"], cvr["i_m2"]], [pvr["i_m1"], pvr["i_m2"]]
    n = int(round(seconds / h))
    rows = np.empty((n + 1, 1 + len(inputs) + 2))
    start = time.perf_counter()
    for j in range(n + 1):
        t = j * h
        y = plant.getReal(y_vr)
        ctrl.setReal(y_cvr, y)
        u = ctrl.getReal(u_cvr)
        plant.setReal(u_vr, u)
        rows[j] = [t, *y, *u]
        if j < n:
            plant.doStep(t, h)
            ctrl.doStep(t, h)
    elapsed = time.perf_counter() - start
    for slave in (plant, ctrl):
        slave.terminate()
        slave.freeInstance()
    shutil.rmtree(plant_dir, ignore_errors=True)
    shutil.rmtree(ctrl_dir, ignore_errors=True)
    return elapsed / n * 1e6, float(rows[-1, 1])


def measure(fmu_dir, controller, seconds):
    """One bare loop in a fresh process: ``(us per sample, q_l1 at the end)``."""
    out = subprocess.run([sys.executable, __file__, "--worker", str(fmu_dir), controller, str(seconds)],
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


#: The two loop lengths [s] whose instruction counts are subtracted (:func:`instructions`).
COUNTED = (0.2, 5.2)


def instructions(fmu_dir, controller, h=1e-3):
    """Machine instructions per sample of the bare loop (callgrind), from 0.2 s to 5.2 s of simulated time."""
    counts = []
    for seconds in COUNTED:
        done = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable,
                               __file__, "--worker", str(fmu_dir), controller, str(seconds)],
                              check=True, capture_output=True, text=True, env=dict(os.environ, PYTHONHASHSEED="0"))
        counts.append(int(re.search(r"Collected : (\d+)", done.stderr).group(1)))
    return (counts[1] - counts[0]) / round((COUNTED[1] - COUNTED[0]) / h)


def build(source_dir, out_dir):
    sys.path.insert(0, str(ROOT))
    from orchestrator.fmu.build import build_all

    build_all(out_dir, source_dir=source_dir, force=True)
    return out_dir


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time per loop [s] (default 20)")
    parser.add_argument("--repeats", type=int, default=3, help="loops per pair and build; the median is shown")
    parser.add_argument("--against", type=Path, help="another fmus source tree, measured alternately")
    parser.add_argument("--instructions", action="store_true",
                        help="count instructions per sample under valgrind instead of timing the loop")
    parser.add_argument("--worker", nargs=3, metavar=("DIR", "CONTROLLER", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        cost, q_end = bare_loop(args.worker[0], args.worker[1], float(args.worker[2]))
        print(cost, repr(q_end))
        return
    if args.instructions and not shutil.which("valgrind"):
        parser.error("--instructions needs valgrind on the PATH")
    with tempfile.TemporaryDirectory() as tmp:
        builds = {"this": build(ROOT / "fmus", Path(tmp) / "this")}
        if args.against:
            builds["against"] = build(args.against.resolve(), Path(tmp) / "against")
        if args.instructions:
            print("bare fmpy Gauss-Seidel loop, instructions per 1 ms sample (callgrind, 0.2 s to 5.2 s)")
            for controller in CONTROLLERS:
                with ThreadPoolExecutor(2) as pool:  # the builds side by side: each count runs one process
                    counts = dict(zip(builds, pool.map(lambda d: instructions(d, controller), builds.values())))
                line = f"  FlexJointPlant + {controller:<10} {counts['this']:9.0f}"
                if args.against:
                    line += f"   against {counts['against']:9.0f}   ratio {counts['this'] / counts['against']:6.3f}"
                print(line)
            return
        costs = {(name, c): [] for name in builds for c in CONTROLLERS}
        ends = {}
        for repeat in range(args.repeats):
            for controller in CONTROLLERS:
                for name, fmu_dir in (list(builds.items())[::-1] if repeat % 2 else builds.items()):
                    cost, ends[name, controller] = measure(fmu_dir, controller, args.seconds)
                    costs[name, controller].append(cost)
    print(f"bare fmpy Gauss-Seidel loop, {args.seconds:g} s at 1 ms, median of {args.repeats} [us/sample]")
    for controller in CONTROLLERS:
        this = statistics.median(costs["this", controller])
        line = f"  FlexJointPlant + {controller:<10} {this:7.1f}"
        if args.against:
            other = statistics.median(costs["against", controller])
            ratio = statistics.median(a / b for a, b in zip(costs["this", controller], costs["against", controller]))
            same = "same" if ends["this", controller] == ends["against", controller] else "DIFFERENT"
            line += f"   against {other:7.1f}   ratio {ratio:5.2f}   q_l1(T) {same}"
            line += "   runs against: " + " ".join(f"{c:.1f}" for c in costs["against", controller])
        print(line, "  runs:", " ".join(f"{c:.1f}" for c in costs["this", controller]))


if __name__ == "__main__":
    main()
