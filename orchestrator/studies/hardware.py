"""The paper's hardware in ``flexcosim paper``: the hw_* experiments, the hardware study, the claims table."""
import dataclasses
from pathlib import Path

from ..cosim import runs
from ..cosim.resolve import resolve
from ..cosim.scenario import expand, load
from ..errors import FlexcosimError
from . import claims, sweeps

EXPERIMENTS = ("hw_c1", "hw_c2", "hw_c3", "hw_int", "hw_pi")
STUDY = "hardware_study"
FIGURE = f"{STUDY}_chatter.png"


def check(scenarios_dir):
    """Resolve every hardware scenario and study point first, so bad input stops before any run.

    Parameters
    ----------
    scenarios_dir : path-like
        The folder with ``hw_*.toml`` and ``hardware_study.toml``.

    Returns
    -------
    experiments : dict
        Name -> resolved scenario of each hardware experiment.
    study : Scenario
        The hardware study's scenario.

    Raises
    ------
    FlexcosimError
        A scenario file is missing.
    ScenarioError
        A scenario or a point of the study is invalid.
    """
    scenarios_dir = Path(scenarios_dir)
    missing = [n for n in EXPERIMENTS + (STUDY,) if not (scenarios_dir / f"{n}.toml").is_file()]
    if missing:
        raise FlexcosimError(f"the hardware scenarios are missing from {scenarios_dir}: {', '.join(missing)}")
    experiments = {name: resolve(load(scenarios_dir / f"{name}.toml")) for name in EXPERIMENTS}
    study = load(scenarios_dir / f"{STUDY}.toml")
    for _, point in expand(study):
        resolve(point)
    return experiments, study


@dataclasses.dataclass(frozen=True)
class Hardware:
    """What the hardware part of ``flexcosim paper`` found.

    Attributes
    ----------
    claims : list of dict
        The paper's claims tested (:func:`orchestrator.studies.claims.claims`).
    c1 : Resolved
        The hardware C1 experiment (its friction and encoders are the report's set-up).
    runs_in_study : int
        The number of runs of the hardware study.
    """

    claims: list
    c1: object
    runs_in_study: int


def run(experiments, study, nominal, out, fmu_dir, jobs, log, figures=None):
    """Run the hardware experiments and study, and test the paper's claims.

    Parameters
    ----------
    experiments, study
        From :func:`check`.
    nominal : dict
        Name -> :class:`~orchestrator.cosim.results.Results` of ``paper_c1 paper_c2 paper_c3
        paper_int``, with their metrics.
    out : pathlib.Path
        The paper's output folder; the study goes to ``out / hardware_study``.
    fmu_dir : path-like
    jobs : int
        Worker processes of the study.
    log : callable
    figures : Figures, optional
        Draws each run's figures, the study's and ``out / hardware_study / FIGURE``; None draws none.

    Returns
    -------
    Hardware
    """
    results = dict(nominal)
    for name, resolved in experiments.items():
        res, _ = runs.run(resolved, out, fmu_dir, figures)
        log(f"{name}: {res.status}, {res.wall_time:.1f} s")
        results[name] = res
    summary = sweeps.sweep(study, out / STUDY, fmu_dir, jobs, log, replace=True, figures=figures)
    if figures is not None:
        figures.hardware_study(summary, out / STUDY / FIGURE)
    c1 = experiments["hw_c1"]
    return Hardware(claims.claims(results, c1.set_point), c1, len(summary))
