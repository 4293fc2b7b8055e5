"""``flexcosim paper``: the paper's experiments, the sampling study, and report.md with figures."""
import dataclasses
import math
from pathlib import Path

import pandas as pd

from fmus.plant.flexjoint import InitialState

from . import hardware, metrics, runs, study, sweeps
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
    """Run the paper's experiments, the step study and the hardware study, and write ``out/report.md``.

    Every experiment runs (CSV, JSON, figures) and is analysed with each
    observer method; the step study's sweep runs into ``out/step_study/``,
    its runs are compared with the sampled-data prediction
    (``out/step_study_comparison.csv``), and each unstable window between
    grid points is probed by one more run. The hardware experiments
    (``hw_*``) and the hardware study (``out/hardware_study/``) then test
    the paper's claims (:mod:`orchestrator.experiments.claims`).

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
    hardware_runs, hardware_study = hardware.check(scenarios_dir)
    out = ensure_folder(out)
    rows, analyses, nominal = [], [], {}
    for name, resolved in experiments.items():
        scenario = resolved.scenario
        res, m = runs.run(resolved, out, fmu_dir)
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
    claims_section = hardware.run(hardware_runs, hardware_study, nominal, out, fmu_dir, jobs, log)
    report = out / "report.md"
    facts = _facts(experiments)
    text = _report(pd.DataFrame(rows), pd.DataFrame(analyses), compared, bounds, probes, facts) + "\n" + claims_section
    _atomic_write(report, lambda h: h.write(text))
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


def _radius(r):
    """ρ with as many decimals as it takes to print it on the right side of 1 (3 at least)."""
    if not math.isfinite(r):
        return str(r)
    for digits in range(3, 16):
        text = f"{r:.{digits}f}"
        if (float(text) < 1.0) == (r < 1.0):
            return text
    return repr(r)


def _settled(prop2, stop_time):
    """The sentence on how many Prop. 2 cases each link has settled in, by the end of the runs.

    Parameters
    ----------
    prop2 : pandas.DataFrame
        The Prop. 2 rows of the experiments table.
    stop_time : str or None
        Their shared run length as text; None when they differ.
    """
    n = len(prop2)
    if n == 0:
        return "No Prop. 2 case ran."
    clauses = []
    for i in (1, 2):
        k = int(prop2[f"settling_time_l{i}"].notna().sum())
        cases = (" Prop. 2 case" if n == 1 else " Prop. 2 cases") if i == 1 or n == 1 else ""
        if n == 1:
            where = f"has {'' if k else 'not '}settled in the one{cases}"
        elif k == 0:
            where = f"has not settled in {'either' if n == 2 else 'any'} of the {n}{cases}"
        elif k == n:
            where = f"has settled in {'both' if n == 2 else f'all {n}'}{cases}"
        else:
            where = f"has settled in {k} of the {n}{cases}"
        clauses.append(f"link {i} {where} (|final error| up to {prop2[f'final_error_l{i}'].abs().max():.2g} rad)")
    start = f"After {stop_time}" if stop_time else "By the end of each run"
    return f"{start}, {clauses[0]}; {clauses[1]}."


def _euler_text(name, limits, analysed):
    """Which observer state's own Euler limit is the smallest, beside the analysed ``max_stable_step``."""
    state, formula, value = min(limits, key=lambda entry: entry[2])
    others = ", ".join(f"{s} {_time(v)}" for s, _, v in limits if s != state)
    text = (f"For {name}, the smallest of these is {state}'s, h = {formula} = {_time(value)}"
            f"{f' (others: {others})' if others else ''}, beside the analysed max_stable_step of ")
    if analysed is None or pd.isna(analysed) or analysed == 0:
        return text + "no finite value: nothing to compare."
    gap = abs(value - analysed) / analysed
    verdict = "they agree to 1 %" if gap <= 0.01 else f"they do not agree to 1 % (they differ by {gap * 100:.3g} %)"
    return text + f"{_time(analysed)}: {verdict}."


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

    def analysed(run, method):
        return analyses.set_index(["run", "observer_method"]).loc[(run, method), "max_stable_step"]

    def limit(run, method):
        value = analysed(run, method)
        if pd.isna(value):
            return f"beyond the scan ({_time(scan_hi)})"
        return f"below the scan ({_time(scan_lo)})" if value == 0 else _time(value)

    slowest = float(analyses.loc[analyses["run"] == C1, "slowest_eigenvalue"].iloc[0])
    time_constant = f", a time constant of {_time(-1 / slowest)}" if slowest < 0 else ""
    prop2 = experiments[experiments["controller"] == "SatPbc"]
    prop2_stops = {_time(setup[run]["stop_time"]) for run in prop2["run"] if run in setup}
    prop2_stop = next(iter(prop2_stops)) if len(prop2_stops) == 1 else None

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
        grid[col] = [f"{'converges' if c else 'does not'} (ρ = {_radius(r)})"
                     for c, r in zip(per_step[col], radius[col])]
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
not a Lyapunov function). Overshoot is in % of the step |q* - q_l(0)|; settling time in s, the first
time after which |q_l - q*| stays within 2 % of the step (empty: not settled by the end of the run).

Motor 1 is damped with D_m1 = {shared("D_m1", "{:.2g}".format)} N m s/rad, and C1's slowest closed-loop
mode is {slowest:.2g}/s{time_constant}. {_settled(prop2, prop2_stop)}
The nominal model has no stiction; the paper's experiments saw a steady-state error, which it
attributes to friction not in the model. The hardware model of the last section adds it.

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

A digital implementation runs the Euler observer. Its analysed limit is {limit(C1, "euler")} for C1 and
{limit(PROP3, "euler")} for Prop. 3. Each observer state's own explicit Euler update (its diagonal term d
of the linearised law at the set point, alone) becomes unstable at h = 2 / |d|.
{_euler_text("C1", facts["euler_limits"][C1], analysed(C1, "euler"))}
{_euler_text("Prop. 3", facts["euler_limits"][PROP3], analysed(PROP3, "euler"))}
With RK4 sub-steps (the continuous law held over the step), only the hold of
the measurements degrades the loop, and the limits are {limit(C1, "rk4")} (C1) and
{limit(PROP3, "rk4")} (Prop. 3). The radius is not monotonic in h, so the limit is the first crossing.

![metrics against the step](step_study/step_study_metrics.png)
"""
