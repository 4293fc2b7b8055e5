"""Benchmark of the batch engine (issue "A batch engine"), whole processes as a user starts them, side by side.

Prints:
1. ``flexcosim montecarlo scenarios/mc_c1.toml --samples N`` (2 jobs) as a whole process: cold (an
   empty cache: numba compiles the loop) and warm (the compiled loop from the cache), with its
   FMU cross-check; then ``scenarios/mc_hw_c1.toml`` (friction and encoders) warm;
2. the cost per run and step [ns] on 1 and on 2 cores, the batch engine beside the FMU path
   (``--engine fmu``), each a whole study of ``--per-step-samples`` / ``--fmu-samples`` samples of 20 s,
   and their ratio;
3. the cost per run at each of ``--scale`` sample counts (runs of ``--scale-stop`` s): the whole
   process over N, and the marginal cost (the wall time beyond that of a 10-sample study, over N - 10);
   with the peak memory of the process and its workers together;
4. the same N-sample study on a Dask ``LocalCluster`` of 2 workers: the same ``montecarlo.csv``
   byte for byte, and its wall time against the local pool's.

Usage: python benchmarks/bench_batch.py [--samples 10000] [--scale 1000,10000,100000] [--scale-stop 2]
       [--per-step-samples 400] [--fmu-samples 6] [--skip-cluster]
"""
import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLEXCOSIM = [sys.executable, "-m", "orchestrator.cli"]
STEP = 0.001  # the controller's and the plant's step in mc_c1 and mc_hw_c1 [s]


def _group_rss(pgid):
    """The resident memory [bytes] of every process of a process group, together."""
    total = 0
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            stat = Path(entry.path, "stat").read_text()
            if int(stat.rsplit(")", 1)[1].split()[2]) != pgid:
                continue
            for line in Path(entry.path, "status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):  # the process ended meanwhile
            continue
    return total


def study(scenario, samples, out, *extra, env=None, stop=None):
    """Run ``flexcosim montecarlo`` as a whole process: ``(wall [s], peak memory of its group [bytes])``."""
    command = [*FLEXCOSIM, "montecarlo", str(ROOT / "scenarios" / scenario), "--samples", str(samples),
               "--out", str(out), *(["--set", f"stop_time={stop}"] if stop else []), *map(str, extra)]
    started, peak = time.perf_counter(), [0]
    process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    done = threading.Event()

    def watch():
        while not done.wait(0.2):
            peak[0] = max(peak[0], _group_rss(process.pid))

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    stdout, stderr = process.communicate()
    done.set()
    watcher.join()
    wall = time.perf_counter() - started
    if process.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({process.returncode}):\n{stdout}\n{stderr[-3000:]}")
    return wall, peak[0]


def per_run_step(wall, samples, stop=20.0):
    """ns per run and step of a study of ``samples`` runs of ``stop`` s."""
    return 1e9 * wall / (samples * round(stop / STEP))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10000)
    parser.add_argument("--scale", default="1000,10000,100000", help="sample counts of the scaling test")
    parser.add_argument("--scale-stop", type=float, default=2.0, help="stop time of the scaling runs [s]")
    parser.add_argument("--per-step-samples", type=int, default=400, help="batch samples of 20 s per core count")
    parser.add_argument("--fmu-samples", type=int, default=6, help="FMU samples of 20 s per core count")
    parser.add_argument("--skip-cluster", action="store_true")
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    cold_cache = dict(os.environ, FLEXCOSIM_CACHE=str(work / "cache"))
    n = args.samples

    print(f"1. flexcosim montecarlo --samples {n} (20 s each, 2 jobs), whole process, with its FMU cross-check")
    cold, _ = study("mc_c1.toml", n, work / "c1_cold", "--jobs", 2, env=cold_cache)
    warm, memory = study("mc_c1.toml", n, work / "c1_warm", "--jobs", 2, env=cold_cache)
    hw, _ = study("mc_hw_c1.toml", n, work / "hw_warm", "--jobs", 2, env=cold_cache)
    print(f"   mc_c1    cold (numba compiles): {cold:7.1f} s")
    print(f"   mc_c1    warm:                  {warm:7.1f} s  (target 60 s; peak memory {memory / 2**20:.0f} MiB)")
    print(f"   mc_hw_c1 warm:                  {hw:7.1f} s  (target 120 s)")

    print("2. cost per run and step [ns], whole studies of 20 s samples (start-up included)")
    rows = {}
    for jobs in (1, 2):
        b, _ = study("mc_c1.toml", args.per_step_samples, work / f"b{jobs}", "--jobs", jobs, env=cold_cache)
        f, _ = study("mc_c1.toml", args.fmu_samples, work / f"f{jobs}", "--jobs", jobs, "--engine", "fmu",
                     env=cold_cache)
        rows[jobs] = per_run_step(b, args.per_step_samples), per_run_step(f, args.fmu_samples)
    for jobs, (b, f) in rows.items():
        print(f"   {jobs} core{'s' if jobs > 1 else ' '}: batch {b:8.0f}   fmu {f:8.0f}   fmu / batch {f / b:6.1f}")
    print(f"   2 cores against 1: batch {rows[1][0] / rows[2][0]:.2f}x, fmu {rows[1][1] / rows[2][1]:.2f}x")

    counts = [int(c) for c in args.scale.split(",") if c]
    print(f"3. cost per run of {args.scale_stop:g} s against the number of samples (2 jobs)")
    base, _ = study("mc_c1.toml", 10, work / "s10", "--jobs", 2, env=cold_cache, stop=args.scale_stop)
    marginal = {}
    for count in counts:
        wall, memory = study("mc_c1.toml", count, work / f"s{count}", "--jobs", 2, env=cold_cache,
                             stop=args.scale_stop)
        marginal[count] = (wall - base) / (count - 10)
        print(f"   {count:7d} samples: {wall:7.1f} s, {1e3 * wall / count:6.2f} ms per run, marginal "
              f"{1e3 * marginal[count]:6.2f} ms per run, peak memory {memory / 2**20:6.0f} MiB")
    if marginal:
        spread = max(marginal.values()) / min(marginal.values()) - 1
        print(f"   marginal cost per run: largest {100 * spread:.0f} % above the smallest (target 20 %)")

    if not args.skip_cluster:
        print(f"4. the {n}-sample study on a LocalCluster of 2 workers against the local pool")
        cluster, _ = study("mc_c1.toml", n, work / "c1_cluster", "--cluster", "local", "--jobs", 2, env=cold_cache)
        same = (work / "c1_cluster" / "montecarlo.csv").read_bytes() == (work / "c1_warm" /
                                                                          "montecarlo.csv").read_bytes()
        print(f"   local pool {warm:.1f} s, LocalCluster {cluster:.1f} s ({100 * (cluster / warm - 1):+.0f} %); "
              f"montecarlo.csv {'identical' if same else 'DIFFERENT'}")
        if not same:
            sys.exit(1)
    print(f"(folders in {work})")


if __name__ == "__main__":
    main()
