"""``flexcosim paper``: the paper's experiments, the sampling study, and report.md with figures."""
import dataclasses
from pathlib import Path

import pandas as pd

from fmus.plant.flexjoint import InitialState

from . import metrics, runs, study, sweeps
from ..analysis import sampled_data as analysis
from ..errors import FlexcosimError
from ..cosim.results import _atomic_write, ensure_folder
from ..cosim.resolve import resolve
from ..cosim.scenario import apply, expand, load, validate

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


def _markdown(frame, floatfmt=".4g"):
    def cell(v):
        if isinstance(v, float):
            return "" if pd.isna(v) else format(v, floatfmt)
        return str(v)

    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def paper(out, fmu_dir="build/fmus", jobs=2, scenarios_dir=None, log=print):
    """Run the paper's experiments and the step study, and write ``out/report.md``.

    Every experiment runs (CSV, JSON, figures) and is analysed with each
    observer method; the step study's sweep runs into ``out/step_study/``,
    its runs are compared with the sampled-data prediction
    (``out/step_study_comparison.csv``), and each unstable window between
    grid points is probed by one more run.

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

    Returns
    -------
    pathlib.Path
        The path of ``report.md``.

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
    step_study = load(scenarios_dir / f"{STUDY}.toml")
    for _, point in expand(step_study):  # every input is checked before anything runs
        resolve(point)
    out = ensure_folder(out)
    rows, analyses = [], []
    for name, resolved in experiments.items():
        scenario = resolved.scenario
        res, m = runs.run(resolved, out, fmu_dir)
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
    summary = sweeps.sweep(step_study, out / STUDY, fmu_dir, jobs, log, replace=True)  # the study of these scenarios
    compared = study.compare(step_study, summary)
    bounds = study.limits(compared)
    probes = []
    for controller, method, step, base in study.probe_steps(step_study, bounds, PROBE_FACTOR):
        raw = apply(apply(base.raw, "controller.step", step), "name", f"probe_{controller}_{method}_{step:g}")
        point = validate(raw, f"{base.source} [probe]")
        resolved = resolve(point)
        res, m = runs.run(resolved, out / STUDY, fmu_dir)
        radius = analysis.analyze(resolved)["spectral_radius"]
        probes.append(dict(controller=controller, observer_method=method, step=step, spectral_radius=radius,
                           predicted_stable=radius < 1.0, converging=m["converging"],
                           activity_ratio=m["activity_ratio"], agree=(radius < 1.0) == m["converging"]))
    probes = pd.DataFrame(probes)
    _atomic_write(out / "step_study_comparison.csv", lambda h: compared.to_csv(h, index=False))
    report = out / "report.md"
    facts = _facts(experiments)
    _atomic_write(report, lambda h: h.write(_report(pd.DataFrame(rows), pd.DataFrame(analyses), compared,
                                                    bounds, probes, facts)))
    return report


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
    c1, prop3 = experiments[C1].law_parameters, experiments[PROP3].law_parameters
    return dict(setup={name: _setup(resolved) for name, resolved in experiments.items()},
                R_cm1={C1: c1.R_cm1, PROP3: prop3.R_cm1},
                x_cm_euler_limit=2.0 / (c1.R_cm1 * (c1.alpha_m1 * c1.beta_m1 + c1.K_c1)),
                converging_ratio=metrics.CONVERGING_RATIO, scan=analysis.SCAN[:2], probe_factor=PROBE_FACTOR)


def _time(seconds):
    """A duration to 3 significant digits, in ms below 1 s."""
    return f"{seconds * 1e3:.3g} ms" if seconds < 1 else f"{seconds:.3g} s"


def _vector(values):
    return "(" + ", ".join(f"{v:g}" for v in values) + ")"


def _shared(setup, key, fmt):
    """``fmt`` of one set-up value: once if every experiment has the same, else per run."""
    texts = {run: fmt(values[key]) for run, values in setup.items()}
    if len(set(texts.values())) == 1:
        return next(iter(texts.values()))
    return "; ".join(f"{text} ({run})" for run, text in texts.items())


def _report(experiments, analyses, compared, bounds, probes, facts):
    """report.md's text: the tables as given, and prose whose numbers come from them and ``facts`` (:func:`_facts`)."""
    setup, (scan_lo, scan_hi) = facts["setup"], facts["scan"]

    def shared(key, fmt=str):
        return _shared(setup, key, fmt)

    def limit(run, method):
        value = analyses.set_index(["run", "observer_method"]).loc[(run, method), "max_stable_step"]
        if pd.isna(value):
            return f"beyond the scan ({_time(scan_hi)})"
        return f"below the scan ({_time(scan_lo)})" if value == 0 else _time(value)

    slowest = float(analyses.loc[analyses["run"] == C1, "slowest_eigenvalue"].iloc[0])
    time_constant = f", a time constant of {_time(-1 / slowest)}" if slowest < 0 else ""
    prop2 = experiments[experiments["controller"] == "SatPbc"]

    def settled(i):
        return (f"in {int(prop2[f'settling_time_l{i}'].notna().sum())}, with |final error| up to "
                f"{prop2[f'final_error_l{i}'].abs().max():.2g} rad")

    initial = shared("initial_state", lambda x: "zero initial state" if not any(x) else f"initial state {_vector(x)}")
    stop_time = shared("stop_time", _time)
    figures = "\n".join(f"| {n} | ![positions]({n}_positions.png) | ![control]({n}_control.png) |"
                        for n in experiments["run"])
    per_step = compared.pivot_table(index="step", columns=["controller", "observer_method"],
                                    values="converging", aggfunc="first")
    radius = compared.pivot_table(index="step", columns=["controller", "observer_method"],
                                  values="spectral_radius", aggfunc="first")
    grid = per_step.copy().astype(object)
    for col in per_step.columns:
        grid[col] = [f"{'converges' if c else 'does not'} (ρ = {r:.3f})" for c, r in zip(per_step[col], radius[col])]
    grid.columns = [f"{c} {m}" for c, m in grid.columns]
    grid.insert(0, "controller step [s]", grid.index)
    agree_all = bool(bounds["agree"].all() and compared["agree"].all() and (probes.empty or probes["agree"].all()))
    probe_text = ("No unstable window lies between grid points." if probes.empty else
                  "Where the radius crosses 1 below the last converging grid step (an unstable window between "
                  f"grid points), one more run probes the window at {facts['probe_factor']:g} x max_stable_step:\n\n"
                  + _markdown(probes))
    return f"""# flexcosim: the paper's experiments, reproduced as FMI co-simulations

Plant `FlexJointPlant.fmu` and one controller FMU, run by flexcosim's master (fmpy, FMI
{shared("fmi_version")}.0 co-simulation, {shared("algorithm")} with delay_steps = {shared("delay_steps")},
zero-order hold). Set point q* = {shared("set_point", _vector)} rad, {initial}, runs of {stop_time},
plant step {shared("plant_step", _time)}, controller step {shared("controller_step", _time)}, nominal model
with the appendix table's parameters, k_tau = {shared("k_tau", _vector)} N m/A and amplifier limits
i_max = {shared("i_max", _vector)} A.

## The experiments

{_markdown(experiments)}

Errors are q_l(T) - q* [rad] at the end of the run (T = {stop_time}); IAE in rad s; currents in A;
`h_zeta_max_increase` is the largest rise of H + H_c [J] (for Prop. 3, H_c adds Phi_sigma, which is
not a Lyapunov function).

Motor 1 is damped with D_m1 = {shared("D_m1", "{:.2g}".format)} N m s/rad, and C1's slowest closed-loop
mode is {slowest:.2g}/s{time_constant}. After {stop_time}, of the {len(prop2)} Prop. 2 cases, link 1 has
settled (a finite settling time) {settled(1)}, link 2 {settled(2)}.
The nominal model has no stiction; the paper's experiments saw a steady-state error, which it
attributes to friction not in the model.

| run | positions | control signals |
|---|---|---|
{figures}

## Linear analysis at the set point

{_markdown(analyses)}

`spectral_radius` is that of the sampled-data loop at the run's `controller_step` [s].
`max_stable_step` [s] is the largest controller step below which the sampled-data loop (plant with
zero-order hold, controller discretised as its FMU does it) is stable: first crossing of the
spectral radius over 1 on a log scan from {_time(scan_lo)} to {_time(scan_hi)}, then bisection.
Empty: stable on the whole scan.

## The sampling study

Controller steps from {_time(compared["step"].min())} to {_time(compared["step"].max())}, observer
states advanced by one Euler update per step (a digital controller) or by RK4 sub-steps of the held
continuous law. Observed: a run *converges* when its command's activity (total variation of i_m) in
the second half of the run is below {facts["converging_ratio"]:g} of the first half's, with no
divergence and finite controller states. Predicted: the spectral radius ρ(h) of the sampled-data
loop at that step is below 1.

{_markdown(grid)}

### Predicted against observed stability limits

{_markdown(bounds)}

On the grid, the first step at which a run stops converging must be the first step at which the
spectral radius reaches 1 (`agree`). {probe_text}

Prediction and observation agree on {int(compared['agree'].sum())} of {len(compared)} swept runs,
on every limit{'' if probes.empty else ' and on every probe'}: **{'yes' if agree_all else 'NO'}**.

A digital implementation runs the Euler observer. Its analysed limit is {limit(C1, "euler")} for C1;
x_cm's explicit Euler update alone becomes unstable at
h = 2 / (R_cm1 (alpha_m1 beta_m1 + K_c1)) = {_time(facts["x_cm_euler_limit"])}.
For Prop. 3 (R_cm1 = {facts["R_cm1"][PROP3]:g} rad/(A s), against C1's {facts["R_cm1"][C1]:g}) it is
{limit(PROP3, "euler")}. With RK4 sub-steps (the continuous law held over the step), only the hold of
the measurements degrades the loop, and the limits are {limit(C1, "rk4")} (C1) and
{limit(PROP3, "rk4")} (Prop. 3). The radius is not monotonic in h, so the limit is the first crossing.

![metrics against the step](step_study/step_study_metrics.png)
"""
