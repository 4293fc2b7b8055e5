"""``flexcosim paper``: the paper's experiments, the sampling study and the hardware, run and compared.

:func:`paper` runs everything and gives back the tables and facts that
``report.md`` states (:class:`Paper`); :mod:`orchestrator.presentation.report`
writes the report from them.
"""
import dataclasses
import json
from pathlib import Path

import pandas as pd

from fmus.plant.flexjoint import InitialState

from ..analysis import sampled_data as analysis
from ..cosim import metrics, runs
from ..cosim.resolve import resolve
from ..cosim.results import ensure_folder
from ..cosim.overrides import apply
from ..cosim.scenario import expand, load, validate
from ..errors import FlexcosimError
from ..storage import atomic_write
from . import hardware, step_study, sweeps
from .folders import ENGINE

EXPERIMENTS = ("paper_c1", "paper_c2", "paper_c3", "paper_int", "pi_pbc")
C1, PROP3 = "paper_c1", "paper_int"  # the experiments the report's prose compares
STUDY = "step_study"
PROBE_FACTOR = 1.1  # an unstable window between grid points is probed at this multiple of max_stable_step
_SHOWN = ("final_error_l1", "final_error_l2", "overshoot_l2", "settling_time_l1", "settling_time_l2", "iae_l1",
          "iae_l2", "max_abs_i_m1", "max_abs_i_m2", "tv_i_m1", "tv_i_m2", "h_zeta_max_increase", "converging")


def default_scenarios():
    """The checkout's ``scenarios/`` folder.

    Returns
    -------
    pathlib.Path
        ``scenarios/`` beside the ``orchestrator`` package (it exists in a source checkout only).
    """
    return Path(__file__).resolve().parents[2] / "scenarios"


@dataclasses.dataclass(frozen=True)
class Paper:
    """What ``flexcosim paper`` found: the tables and facts of ``report.md``.

    Attributes
    ----------
    experiments : pandas.DataFrame
        One row per experiment: ``run``, ``controller``, ``status`` and the main metrics.
    analyses : pandas.DataFrame
        One row per experiment and observer method: the linear analysis.
    compared : pandas.DataFrame
        The step study's runs against the prediction (:func:`orchestrator.studies.step_study.compare`).
    bounds : pandas.DataFrame
        The predicted against the observed limits (:func:`orchestrator.studies.step_study.limits`).
    probes : pandas.DataFrame
        The runs that probe unstable windows between grid points (empty if there are none).
    facts : dict
        The values the report's prose states besides its tables (:func:`_facts`).
    hardware : Hardware
        The hardware experiments and the paper's claims (:func:`orchestrator.studies.hardware.run`).
    """

    experiments: object
    analyses: object
    compared: object
    bounds: object
    probes: object
    facts: dict
    hardware: object


def paper(out, fmu_dir="build/fmus", jobs=2, scenarios_dir=None, log=print, figures=None):
    """Run the paper's experiments, the step study and the hardware study into ``out``.

    Every experiment runs (CSV, JSON, figures) and is analysed with each
    observer method; the step study's sweep runs into ``out/step_study/``,
    its runs are compared with the sampled-data prediction
    (``out/step_study_comparison.csv``), and each unstable window between
    grid points is probed by one more run. The hardware experiments
    (``hw_*``) and the hardware study (``out/hardware_study/``) then test
    the paper's claims (:mod:`orchestrator.studies.claims`).

    Parameters
    ----------
    out : path-like
        Output folder (created if missing).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (built there if needed).
    jobs : int
        Parallel runs of the sweep.
    scenarios_dir : path-like, optional
        Folder holding the experiments' and the study's TOML files
        (default: :func:`default_scenarios`).
    log : callable
        Called with one progress line per experiment and per sweep.
    figures : Figures, optional
        Draws every run's and every sweep's figures (:class:`orchestrator.presentation.figures.Figures`);
        None draws none.

    Returns
    -------
    Paper

    Raises
    ------
    FlexcosimError
        A scenario is missing or invalid, or an FMU or output-folder problem.
    """
    scenarios_dir = Path(scenarios_dir) if scenarios_dir else default_scenarios()
    missing = [n for n in EXPERIMENTS + (STUDY,) if not (scenarios_dir / f"{n}.toml").is_file()]
    if missing:
        raise FlexcosimError(f"the paper's scenarios are missing from {scenarios_dir}: {', '.join(missing)} "
                             f"(pass --scenarios DIR; they ship in the source checkout's scenarios/)")
    experiments = {name: resolve(load(scenarios_dir / f"{name}.toml")) for name in EXPERIMENTS}
    study = load(scenarios_dir / f"{STUDY}.toml")
    for _, point in expand(study):  # every input is checked before anything runs
        resolve(point)
    hardware_runs, hardware_study = hardware.check(scenarios_dir)
    out = ensure_folder(out)
    rows, analyses, nominal = [], [], {}
    for name, resolved in experiments.items():
        scenario = resolved.scenario
        res, m = runs.run(resolved, out, fmu_dir, figures)
        nominal[name] = res
        log(f"{name}: {res.status}, {res.wall_time:.1f} s")
        rows.append(dict(run=name, controller=scenario.controller.fmu, status=res.status,
                         **{k: m[k] for k in _SHOWN if k in m}))
        stateless = resolved.controller.model.stateless
        for method in ("rk4",) if stateless else ("rk4", "euler"):
            variant = resolve(load(scenarios_dir / f"{name}.toml",
                                   [] if stateless else [f"controller.parameters.observer_method={method}"]))
            a = analysis.analyze(variant)
            analyses.append(dict(run=name, observer_method="-" if stateless else method,
                                 conditions="all hold" if all(c["holds"] for c in a["conditions"].values())
                                 else "VIOLATED", hurwitz=a["hurwitz"],
                                 slowest_eigenvalue=max(e[0] for e in a["eigenvalues"] if
                                                        abs(e[0]) > 1e-12 or abs(e[1]) > 1e-12),
                                 controller_step=a["controller_step"],
                                 spectral_radius=f"{a['spectral_radius']:.6f}",
                                 max_stable_step=a["max_stable_step"],
                                 decoupled=", ".join(a["decoupled_states"])))
    summary = sweeps.sweep(study, out / STUDY, fmu_dir, jobs, log, replace=True, figures=figures)
    compared = step_study.compare(study, summary)
    bounds = step_study.limits(compared)
    probes = []
    for controller, method, step, base in step_study.probe_steps(study, bounds, PROBE_FACTOR):
        raw = apply(apply(base.raw, "controller.step", step), "name", f"probe_{controller}_{method}_{step:g}")
        point = validate(raw, f"{base.source} [probe]")
        resolved = resolve(point)
        res, m = runs.run(resolved, out / STUDY, fmu_dir, figures)
        radius = analysis.analyze(resolved)["spectral_radius"]
        probes.append(dict(controller=controller, observer_method=method, step=step, spectral_radius=radius,
                           predicted_stable=radius < 1.0, converging=m["converging"],
                           activity_ratio=m["activity_ratio"], agree=(radius < 1.0) == m["converging"]))
    probes = pd.DataFrame(probes)
    atomic_write(out / "step_study_comparison.csv", lambda h: compared.to_csv(h, index=False))
    found = hardware.run(hardware_runs, hardware_study, nominal, out, fmu_dir, jobs, log, figures)
    facts = _facts(experiments)
    facts["engines"] = {folder: json.loads((out / folder / ENGINE).read_text()) for folder in (STUDY, hardware.STUDY)}
    return Paper(pd.DataFrame(rows), pd.DataFrame(analyses), compared, bounds, probes, facts, found)


def _setup(resolved):
    """What the report states about one experiment's set-up, from its resolved scenario."""
    scenario, plant = resolved.scenario, resolved.plant_parameters
    return dict(set_point=tuple(resolved.set_point),
                initial_state=dataclasses.astuple(resolved.plant.get(InitialState)),
                stop_time=scenario.stop_time, plant_step=scenario.plant.step, controller_step=scenario.controller.step,
                fmi_version=scenario.fmi_version, algorithm=scenario.algorithm, delay_steps=scenario.delay_steps,
                k_tau=(plant.k_tau1, plant.k_tau2), i_max=(plant.i_max1, plant.i_max2), D_m1=plant.D_m1)


def _facts(experiments):
    """The values the report's prose states besides its tables: set-ups, law parameters, thresholds."""
    return dict(setup={name: _setup(resolved) for name, resolved in experiments.items()},
                euler_limits={run: _euler_limits(experiments[run].law_parameters) for run in (C1, PROP3)},
                converging_ratio=metrics.CONVERGING_RATIO, scan=analysis.SCAN[:2], probe_factor=PROBE_FACTOR)


def _euler_limits(P):
    """Each observer state's explicit Euler limit h = 2 / |d|, d its own diagonal term at the set point.

    At q = q* and x_c = 0 the Jacobian's diagonal is -R_cl_i alpha_l_i beta_l_i for x_cl_i (none when
    alpha_l_i = 0), -R_cm_i (alpha_m_i beta_m_i + K_c_i) for x_cm_i, and for Prop. 3's sigma_i
    -K_sigma_i (the Hessian term's derivative in sigma is multiplied by q_m - q* = 0).

    Parameters
    ----------
    P : object
        Law parameters with the per-joint fields ``alpha_l1``, ... (``K_sigma1`` ... when sigma exists).

    Returns
    -------
    list of tuple
        ``(state, formula, limit [s])`` per observer state, in state order.
    """
    def get(stem, i):
        return getattr(P, f"{stem}{i}")

    out = [(f"x_cl{i}", f"2 / (R_cl{i} alpha_l{i} beta_l{i})",
            2.0 / (get("R_cl", i) * get("alpha_l", i) * get("beta_l", i)))
           for i in (1, 2) if get("alpha_l", i) != 0]
    out += [(f"x_cm{i}", f"2 / (R_cm{i} (alpha_m{i} beta_m{i} + K_c{i}))",
             2.0 / (get("R_cm", i) * (get("alpha_m", i) * get("beta_m", i) + get("K_c", i)))) for i in (1, 2)]
    out += [(f"sigma{i}", f"2 / K_sigma{i}", 2.0 / get("K_sigma", i)) for i in (1, 2) if hasattr(P, f"K_sigma{i}")]
    return out


