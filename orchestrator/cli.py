"""The ``flexcosim`` command line: thin argparse handlers over the library."""
import argparse
import json
import os
import sys
from pathlib import Path

FMUS = "build/fmus"  # in a checkout; elsewhere a per-user cache (orchestrator.fmu.build.default_fmu_dir)


def _resolved(args):
    from .cosim.resolve import resolve
    from .cosim.overrides import blame_overrides
    from .errors import ScenarioError
    from .interop.sources import load

    try:
        return resolve(load(args.scenario, args.set))
    except ScenarioError as error:
        raise blame_overrides(error, args.scenario, args.set) from None


def _build(args):
    from .fmu.build import build_all

    build_all(args.out, force=args.force, log=print, fmi=args.fmi)


def _list(args):
    from .fmu import catalog
    from .fmu.build import build_all

    paths = build_all(args.fmus)
    if args.markdown:
        print(catalog.markdown(paths))
        return
    for model, path in paths.items():
        print(f"{model}  ({path})")
        for row in catalog.variables(path):
            print(f"  {row['name']:16s} {row['causality']:10s} {row['unit']:11s} {str(row['start']):>10s}  "
                  f"{row['description']}")


def _run(args):
    from .cosim.resolve import with_own_models
    from .cosim.runs import run
    from .presentation.figures import Figures

    if args.out == "-" and args.format != "csv":
        from .errors import FlexcosimError

        raise FlexcosimError(f"--out - writes the table to stdout as CSV; --format {args.format} needs a folder "
                             f"(--out DIR)")
    figures = Figures(args.figure_format)
    resolved = _resolved(args)
    if resolved.scenario.sweep:
        keys = ", ".join(k for k, _ in resolved.scenario.sweep)
        print(f"flexcosim run: note: {args.scenario} has a [sweep] table ({keys}); this runs its base scenario "
              f"only (flexcosim sweep runs the sweep)", file=sys.stderr)
    if resolved.scenario.montecarlo:
        print(f"flexcosim run: note: {args.scenario} has a [montecarlo] table; this runs its base scenario only "
              f"(flexcosim montecarlo samples it)", file=sys.stderr)
    if args.out == "-":  # the table on stdout, for a pipe; what would be printed goes to stderr
        return _run_to_stdout(resolved, args.fmus)
    simulator = None
    if args.engine == "batch":
        from .batch.runs import simulate_one as simulator

        resolved = with_own_models(resolved)
    res, m = run(resolved, args.out, args.fmus, figures, table_format=args.format, simulator=simulator)
    for figure, why in res.info.get("figures_left_out", {}).items():  # record left their columns out
        print(f"flexcosim run: note: {figure} not drawn: {why}", file=sys.stderr)
    print(f"{res.name}: {res.status}; {len(res.table)} rows in {res.wall_time:.2f} s -> "
          f"{Path(args.out) / f'{res.name}.{args.format}'}")
    for key, value in m.items():
        print(f"  {key:22s} {value}")
    return 1 if res.diverged else 0


def _plot(args):
    from .presentation.result_plot import plot

    print(f"figure: {plot(args.result, args.signals, args.out, args.figure_format)}")


def _run_to_stdout(resolved, fmu_dir):
    from . import api

    res = api.run(resolved.scenario, fmu_dir=fmu_dir, figures=False)
    # the status first: a reader that leaves early (`| head`) takes nothing from it, nor from the exit code
    print(f"{res.name}: {res.status}; {len(res.table)} rows in {res.wall_time:.2f} s -> stdout", file=sys.stderr)
    from .cosim.columns import for_csv

    try:
        for_csv(res.table).to_csv(sys.stdout, index=False)  # a Binary column as hex, as in <name>.csv
        sys.stdout.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so that the exit's flush is quiet
    return 1 if res.diverged else 0


def _where(args):
    """The keyword arguments that say where and how runs execute: --jobs, --cluster, --scheduler, --engine."""
    return dict(jobs=args.jobs, cluster=args.cluster, scheduler=args.scheduler, engine=args.engine,
                crosscheck=args.crosscheck)


def _sweep(args):
    from .presentation.figures import Figures
    from .studies.sweeps import sweep

    scenario = _resolved(args).scenario
    if scenario.montecarlo:
        print(f"flexcosim sweep: note: {args.scenario} has a [montecarlo] table; this runs its base scenario only "
              f"(flexcosim montecarlo samples it)", file=sys.stderr)
    summary = sweep(scenario, args.out, args.fmus, replace=args.replace, table_format=args.format, figures=Figures(),
                    **_where(args))
    print(f"summary: {Path(args.out) / 'summary.csv'} ({len(summary)} runs)")


def _montecarlo(args):
    from .presentation.figures import Figures
    from .studies.montecarlo import montecarlo

    study = montecarlo(_resolved(args).scenario, args.out, args.fmus, samples=args.samples, seed=args.seed,
                       replace=args.replace, tables=args.tables, table_format=args.format, figures=Figures(),
                       **_where(args))
    print(f"montecarlo: {Path(args.out) / 'montecarlo.csv'} ({study.describe()}); "
          f"statistics: {Path(args.out) / 'montecarlo.json'}")


def _analyze(args):
    from .analysis.sampled_data import analyze
    from .cosim.resolve import with_own_models

    result = analyze(with_own_models(_resolved(args)))  # an SSP archive of flexcosim's FMUs is analysed too
    if args.json:
        from .cosim.results import strict_json

        print(json.dumps(strict_json(result), indent=2, allow_nan=False))  # strict, as the result files
        return
    print(f"{result['model']}: observer_method={result['observer_method']}, algorithm={result['algorithm']}, "
          f"delay_steps={result['delay_steps']}, controller step {result['controller_step']:g} s")
    timing = (result["command_delay"], result["measurement_delay"], result["computation_delay"])
    if timing != (result["delay_steps"], 0, 0.0):  # the system's delays, where the master's do not say them
        print(f"  loop: command delay {timing[0]}, measurement delay {timing[1]} (controller samples), "
              f"computation delay {timing[2]:g} of a step")
    if result["sensors"]:
        print(f"  sensors taken as unity gain: {', '.join(result['sensors'])}")
    for item in result["left_out"]:
        print(f"  left out: {item}")
    for name, c in result["conditions"].items():
        print(f"  {'holds ' if c['holds'] else 'FAILS '} {name}  (margin {c['margin']:.6g})")
    print(f"  continuous-time loop Hurwitz: {result['hurwitz']}"
          + (f" (decoupled, excluded: {', '.join(result['decoupled_states'])})" if result["decoupled_states"] else ""))
    slowest = max(result["eigenvalues"], key=lambda e: e[0])
    print(f"  slowest eigenvalue {slowest[0]:.6g} {slowest[1]:+.6g}j")
    print(f"  sampled-data spectral radius {result['spectral_radius']:.9f}")
    limit = result["max_stable_step"]
    print(f"  max_stable_step {'> %g s (whole scan)' % result['scanned_steps'][1] if limit is None else '%.6g s' % limit}")


def _export(args):
    from .interop import export

    export.check_consumer(args.format, args.consumer)
    resolved = _resolved(args)
    path = (export.osp if args.format == "osp" else export.ssp)(resolved, args.out, args.fmus)
    print(f"{args.format}: {path}")
    print(export.note(resolved.scenario, args.format, args.consumer))


def _crosscheck(args):
    from .interop.crosscheck import write

    for model, folder in write(args.out, args.fmus).items():
        print(f"{model:15s} {folder}")


def _paper(args):
    from .api import paper

    report = paper(args.out, args.fmus, args.jobs, args.scenarios, log=print)
    print(f"report: {report}")


def _where_arguments(p):
    p.add_argument("--jobs", type=int, default=None,
                   help="parallel runs: local worker processes (default: 2), or the workers of --cluster local "
                        "(default: one per core)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--cluster", choices=("local",), default=None,
                       help="run on a Dask LocalCluster started on this machine (processes of one thread)")
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run on the Dask cluster of the scheduler at ADDRESS, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--replace", action="store_true",
                   help="replace the runs of another sweep or study in --out instead of refusing")
    p.add_argument("--engine", choices=("auto", "batch", "fmu"), default="auto",
                   help="what runs them: the batch engine (the FMUs' equations compiled, many runs at once), "
                        "the FMU co-simulation, or auto (default): the batch engine wherever it runs the scenario")
    p.add_argument("--crosscheck", type=int, default=3, metavar="N",
                   help="on the batch engine, run N of the runs on both engines and compare them (default: 3; "
                        "0: none); a difference beyond 1e-8 rad fails the study (exit 5)")


def _figure_format(p):
    p.add_argument("--figure-format", choices=("png", "svg", "pdf"), default="png",
                   help="format of the figures (default: png, 150 dpi; svg and pdf keep text as text)")


def _table_format(p, which="each run's table"):
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help=f"format of {which}: csv (default) or parquet (needs pyarrow; the units in its metadata)")


def make_parser():
    parser = argparse.ArgumentParser(prog="flexcosim", description="Co-simulate the paper's flexible-joint robot "
                                     "and its saturated PBCs as FMI 2.0 FMUs.")
    from .version import __version__

    parser.add_argument("--version", action="version", version=f"flexcosim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    parser.commands = {}  # name -> its parser, which reports an unknown option with its own usage

    def command(name, handler, help, scenario=False, out=None):
        p = parser.commands[name] = sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".")
        if scenario:
            p.add_argument("scenario", help="scenario TOML file, or an SSP 1.0 archive (.ssp)")
            p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                           help="override a dotted key with a TOML value (a bare word is a string)")
        if out:
            p.add_argument("--out", default=out, help=f"output folder (default: {out})")
        if name not in ("build", "plot"):
            p.add_argument("--fmus", default=None,
                           help=f"FMU folder, built if needed (default: {FMUS} in a checkout, else a per-user cache)")
        p.set_defaults(handler=handler)
        return p

    p = command("build", _build, "build the FMUs (only those whose sources changed)")
    p.add_argument("--out", default=None, help="output folder (default: build/fmus, or build/fmus/fmi3)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default: 2)")
    p.add_argument("--force", action="store_true", help="rebuild even when up to date")
    p = command("list", _list, "every FMU with every variable (causality, unit, start, description)")
    p.add_argument("--markdown", action="store_true", help="print Markdown tables (as in the README)")
    p = command("run", _run, "run one scenario: table (CSV or Parquet), figures, metrics", scenario=True,
                out="out")
    _figure_format(p)
    _table_format(p, "the table")
    p.add_argument("--engine", choices=("fmu", "batch"), default="fmu",
                   help="the FMU co-simulation (default), or the batch engine, for comparison")
    p = command("plot", _plot, "plot columns of a result table against time, one panel per unit")
    p.add_argument("result", help="a result <name>.csv or <name>.parquet (with its <name>.json and "
                   "<name>.units.json)")
    p.add_argument("--signals", nargs="+", default=None, metavar="SIG",
                   help="columns to draw (default: the plant's link and motor angles, the controller's commands)")
    p.add_argument("--out", default=None, help="figure file (default: <name>_plot.<format> beside the table)")
    _figure_format(p)
    p = command("sweep", _sweep, "run a scenario's [sweep]: one table per run, summary.csv, figures",
                scenario=True, out="out")
    _where_arguments(p)
    _table_format(p)
    p = command("montecarlo", _montecarlo, "sample a scenario's [montecarlo] distributions: montecarlo.csv, "
                "statistics, figures", scenario=True, out="out")
    p.add_argument("--samples", type=int, default=None, metavar="N",
                   help="number of samples (default: samples in [montecarlo])")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed (default: seed in [montecarlo])")
    p.add_argument("--tables", action="store_true",
                   help="keep each sample's table (<run>.csv or .parquet), not only its metrics")
    _where_arguments(p)
    _table_format(p, "the tables of --tables")
    p = command("analyze", _analyze, "linearised closed loop and sampled-data stability", scenario=True)
    p.add_argument("--json", action="store_true", help="print JSON")
    p = command("export", _export, "export the system as an OSP folder (libcosim) or an SSP 1.0 archive",
                scenario=True)
    p.add_argument("--format", choices=("osp", "ssp"), required=True)
    p.add_argument("--out", required=True, help="folder (osp) or .ssp file (ssp)")
    p.add_argument("--for", dest="consumer", default=None, metavar="TOOL",
                   help="the tool it is meant for (flexcosim, libcosim, fmpy): refused if that tool would ignore "
                        "what the export carries (fmpy: an SSD's parameters, stop time and steps; flexcosim and "
                        "fmpy: an OSP folder)")
    command("crosscheck", _crosscheck, "write FMI cross-check bundles (FMU, _in.csv, _ref.csv, _ref.opt)",
            out="out/crosscheck")
    p = command("paper", _paper, "the paper's experiments, the step study and report.md", out="out/paper")
    p.add_argument("--jobs", type=int, default=2, help="parallel runs (default: 2)")
    p.add_argument("--scenarios", default=None, help="folder of the paper's scenarios (default: scenarios/)")
    return parser


def main(argv=None):
    parser = make_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # argparse would report them with the top-level usage, which lists no option of the command
        parser.commands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    from .errors import EnginesDisagree, FlexcosimError, PostprocessError, WorkerLost

    if getattr(args, "fmus", "") is None:
        from .fmu.build import default_fmu_dir, in_checkout

        args.fmus = str(default_fmu_dir())
        if not in_checkout():
            print(f"flexcosim {args.command}: FMUs in {args.fmus} (a per-user cache, as this is no flexcosim "
                  f"checkout; --fmus DIR chooses another folder)", file=sys.stderr)

    try:
        return args.handler(args) or 0
    except PostprocessError as error:
        print(f"flexcosim {args.command}: error: {error}", file=sys.stderr)
        return 3
    except WorkerLost as error:
        print(f"flexcosim {args.command}: error: {error}", file=sys.stderr)
        return 4
    except EnginesDisagree as error:
        print(f"flexcosim {args.command}: error: {error}", file=sys.stderr)
        return 5
    except FlexcosimError as error:
        print(f"flexcosim {args.command}: error: {error}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader left (`flexcosim list | head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as interrupt:
        resumes = "; the finished runs are kept, and the same command again does the rest" \
            if args.command in ("sweep", "montecarlo") else ""
        print(f"flexcosim {args.command}: interrupted{resumes}", file=sys.stderr)
        return 128 + getattr(interrupt, "signum", 2)


if __name__ == "__main__":
    sys.exit(main())
