"""Benchmark of speed and scale, measured side by side in one run (issue "Speed and scale", item 6).

Prints, each as a ratio against its baseline measured in the same run (median of ``--repeats``):
1. the bare fmpy Gauss-Seidel loop's cost per sample of each FMU pair (:mod:`bench_fmus`);
2. ``flexcosim run scenarios/paper_c1.toml`` against a process running the bare loop over the
   same FMUs for the same 20 s, whole process against whole process;
3. flexcosim (``flexcosim run`` of paper_c1 under ``jacobi``, libcosim's algorithm) against a
   process that runs the OSP export of the same system in libcosimpy, same FMUs and steps;
4. a sweep of ``--sweep-runs`` runs with 1 job and with 2 jobs (the speed-up);
5. the same sweep on a ``LocalCluster`` of 2 workers against the local pool (overhead per run);
6. the wall time of a ``--samples``-sample Monte Carlo of ``scenarios/mc_c1.toml`` (2 jobs).

Usage: python benchmarks/bench_scale.py [--repeats 3] [--samples 100] [--sweep-runs 8]
"""
import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_fmus  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
C1 = ROOT / "scenarios" / "paper_c1.toml"
FLEXCOSIM = [sys.executable, "-m", "orchestrator.cli"]


def timed(command, **kwargs):
    """Wall time [s] of a command as a whole process; it must succeed."""
    started = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, cwd=ROOT, **kwargs)
    return time.perf_counter() - started


def bare_process(fmu_dir, seconds=20.0):
    """The command of a process that runs the bare loop over ``fmu_dir``'s plant and SatPbc."""
    return [sys.executable, str(Path(bench_fmus.__file__)), "--worker", str(fmu_dir), "SatPbc", str(seconds)]


def libcosim_process(xml):
    code = ("from orchestrator.interop import osp_run; "
            f"osp_run.run({str(xml)!r}, 20.0, 0.001, {{'plant': ['q_l1', 'q_l2', 'q_m1', 'q_m2']}})")
    return [sys.executable, "-c", code]


def paired(first, second, repeats):
    """Medians of two commands' wall times and of their ratio, run alternately (ABBA) under the same load.

    A command is a list, or a callable that gives a new one for each run (a fresh output folder).
    """
    a, b, ratios = [], [], []
    for k in range(repeats):
        pair = (first, second) if k % 2 == 0 else (second, first)
        times = [timed(command() if callable(command) else command) for command in pair]
        ta, tb = times if k % 2 == 0 else times[::-1]
        a.append(ta)
        b.append(tb)
        ratios.append(ta / tb)
    return statistics.median(a), statistics.median(b), statistics.median(ratios)


def sweep_scenario(folder, runs):
    """paper_c1 at 5 s as a sweep of ``runs`` runs over the controller step."""
    steps = [0.001 * (k + 1) for k in range(runs)]
    path = Path(folder) / "bench_sweep.toml"
    text = C1.read_text().replace("stop_time = 20.0", "stop_time = 5.0").replace('name = "paper_c1"',
                                                                                 'name = "bench_sweep"')
    path.write_text(text + f'\n[sweep]\n"controller.step" = {steps}\n')
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--sweep-runs", type=int, default=8)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmus = tmp / "fmus"
        subprocess.run(FLEXCOSIM + ["build", "--out", str(fmus)], check=True, capture_output=True, cwd=ROOT)
        print("1. bare fmpy Gauss-Seidel loop, 20 s at 1 ms [us/sample]")
        for controller in bench_fmus.CONTROLLERS:
            costs = [bench_fmus.measure(fmus, controller, 20.0)[0] for _ in range(args.repeats)]
            print(f"   FlexJointPlant + {controller:10s} {statistics.median(costs):7.1f}")

        run = FLEXCOSIM + ["run", str(C1), "--out", str(tmp / "run"), "--fmus", str(fmus)]
        ours, bare, ratio = paired(run, bare_process(fmus), args.repeats)
        print(f"2. flexcosim run paper_c1 {ours:.2f} s, bare loop process {bare:.2f} s: {ratio:.2f} x")

        from orchestrator.cosim.resolve import resolve
        from orchestrator.cosim.scenario import load
        from orchestrator.interop import export

        xml = export.osp(resolve(load(C1, ["master.algorithm=jacobi"])), tmp / "osp", fmus)
        jacobi = run + ["--set", "master.algorithm=jacobi"]
        ours, theirs, ratio = paired(jacobi, libcosim_process(xml), args.repeats)
        print(f"3. flexcosim run (jacobi) {ours:.2f} s, libcosimpy {theirs:.2f} s: libcosimpy / flexcosim = "
              f"{1 / ratio:.2f}")

        scenario = sweep_scenario(tmp, args.sweep_runs)

        def sweep(*extra):  # a new folder for every run, so that no run is taken as finished
            return lambda: FLEXCOSIM + ["sweep", str(scenario), "--out", str(tmp / f"sweep-{time.monotonic_ns()}"),
                                        "--fmus", str(fmus), *extra]

        one, two, ratio = paired(sweep("--jobs", "1"), sweep("--jobs", "2"), args.repeats)
        print(f"4. sweep of {args.sweep_runs} runs (5 s each): 1 job {one:.1f} s, 2 jobs {two:.1f} s: "
              f"speed-up {ratio:.2f}")
        cluster, pool, _ = paired(sweep("--cluster", "local", "--jobs", "2"), sweep("--jobs", "2"), args.repeats)
        print(f"5. the same on a LocalCluster of 2 workers {cluster:.1f} s, local pool {pool:.1f} s: "
              f"{(cluster - pool) / args.sweep_runs * 1e3:+.0f} ms per run")

        wall = timed(FLEXCOSIM + ["montecarlo", str(ROOT / "scenarios" / "mc_c1.toml"), "--samples",
                                  str(args.samples), "--out", str(tmp / "mc"), "--fmus", str(fmus), "--jobs", "2"])
        print(f"6. Monte Carlo of mc_c1, {args.samples} samples of 20 s, 2 jobs: {wall:.0f} s "
              f"({wall / args.samples:.2f} s per sample)")


if __name__ == "__main__":
    main()
