"""The paper's hardware in ``flexcosim paper``: the hw_* experiments, the hardware study, the claims table."""
from pathlib import Path

from ..cosim.resolve import resolve
from ..cosim.scenario import expand, load
from ..errors import FlexcosimError
from . import claims, plots, runs, sweeps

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


def run(experiments, study, nominal, out, fmu_dir, jobs, log):
    """Run the hardware experiments and study; the report's section on the paper's claims.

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

    Returns
    -------
    str
        The markdown section: the claims table, the hardware runs and the study's figure.
    """
    results = dict(nominal)
    for name, resolved in experiments.items():
        res, _ = runs.run(resolved, out, fmu_dir)
        log(f"{name}: {res.status}, {res.wall_time:.1f} s")
        results[name] = res
    summary = sweeps.sweep(study, out / STUDY, fmu_dir, jobs, log, replace=True)
    plots.hardware_study(summary, out / STUDY / FIGURE)
    q_ref = experiments["hw_c1"].set_point
    table = claims.claims(results, q_ref)
    return _section(table, experiments["hw_c1"], len(summary))


def _section(table, c1, runs_in_study):
    plant = c1.plant_parameters
    encoder = c1.component("encoder").values
    counts = sorted({int(encoder.get(f"counts_{c}", 4096)) for c in ("q_l1", "q_l2", "q_m1", "q_m2")})
    return f"""## The paper's claims

The hardware model adds what the paper names as the cause of its steady-state error: motor friction
with exact stick, static F_s = {plant.F_s1:g}, {plant.F_s2:g} N m and Coulomb F_c = {plant.F_c1:g},
{plant.F_c2:g} N m (with k_tau = {plant.k_tau1:g} N m/A, the 0.12 A below which "the actuators are not able
to provoke any displacement"), and encoders of {", ".join(map(str, counts))} counts/rev between plant
and controller (`hw_c1` ... `hw_pi`; the PI-PBC estimates its velocities by backward difference of the
encoder's angles). Every verdict and number below is computed from the runs.

{claims.markdown(table)}

A steady error is one of at least {claims.ERROR_TOL:g} rad that moved less than {claims.SETTLED:g} of itself
over the last {claims.DRIFT_WINDOW:g} s; oscillation is the links' travel beyond their net motion; chatter is
the total variation of i_m1 + i_m2 per second over the last 5 s.

### The hardware study

{runs_in_study} runs: encoder resolution x controller step x controller, friction on
(`hardware_study/summary.csv`).

![chatter and final error against the step](hardware_study/{FIGURE})
"""
