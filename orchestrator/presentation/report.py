"""``report.md`` of ``flexcosim paper``: its tables as found, and prose whose every number is computed.

:func:`write` turns what :func:`orchestrator.studies.paper.paper` found into
the report: the experiments and their figures, the linear analysis, the
sampling study against its prediction, and the paper's claims on the
hardware model.
"""
import math

import pandas as pd

from fmus.sensor import encoder

from ..storage import atomic_write
from ..studies import claims, hardware
from ..studies.paper import C1, PROP3


def write(found, out):
    """Write ``out/report.md`` from what ``flexcosim paper`` found.

    Parameters
    ----------
    found : Paper
        From :func:`orchestrator.studies.paper.paper`.
    out : pathlib.Path
        The paper's output folder.

    Returns
    -------
    pathlib.Path
        The path of ``report.md``.
    """
    text = (_report(found.experiments, found.analyses, found.compared, found.bounds, found.probes, found.facts)
            + "\n" + hardware_section(found.hardware, found.facts["engines"]["hardware_study"]))
    report = out / "report.md"
    atomic_write(report, lambda h: h.write(text))
    return report


def _markdown(frame, floatfmt=".4g"):
    def cell(v):
        if isinstance(v, float):
            return "" if pd.isna(v) else format(v, floatfmt)
        return str(v)

    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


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


def engine_text(record, runs):
    """The sentences of a study's engine: which ran its runs, why, and (the batch engine) its cross-check.

    Parameters
    ----------
    record : dict
        The study's ``engine.json``.
    runs : int
        How many runs the study has.

    Returns
    -------
    str
    """
    text = f"The {runs} runs ran on the {record['name']} engine ({record['why']})."
    check = record.get("crosscheck")
    if check:
        names = ", ".join(c["name"] for c in check["runs"])
        text += (f" {len(check['runs'])} of them ({names}) also ran as FMU co-simulations: their largest "
                 f"difference of any plant angle over the whole run is {check['largest_difference_rad']:.3g} rad "
                 f"(tolerance {check['tolerance_rad']:g} rad), and they {'agree' if check['agree'] else 'DISAGREE'}.")
    return text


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

{engine_text(facts["engines"]["step_study"], len(compared))}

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


def claims_markdown(rows):
    """The claims table as markdown, with the explanations below it.

    Parameters
    ----------
    rows : list of dict
        From :func:`orchestrator.studies.claims.claims`.

    Returns
    -------
    str
    """
    lines = ["| claim | the paper | nominal model | with friction and encoders |", "|---|---|---|---|"]
    for row in rows:
        cells = [row["claim"], f"\"{row['quote']}\""] + [f"**{v}**: {text}" for v, text in (row["nominal"],
                                                                                          row["hardware"])]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")  # |e| must not end a cell
    notes = [f"- *{row['claim']}*: {row['why']}" for row in rows if row["why"]]
    return "\n".join(lines + [""] + notes)


def hardware_section(found, engine):
    """report.md's section on the paper's claims: the hardware set-up, the claims table, the study's figure.

    Parameters
    ----------
    found : Hardware
        From :func:`orchestrator.studies.hardware.run`.
    engine : dict
        The hardware study's ``engine.json`` (:func:`engine_text`).

    Returns
    -------
    str
    """
    c1 = found.c1
    plant = c1.plant_parameters
    P_encoder = c1.component("encoder").get(encoder.EncoderParameters)
    counts = sorted({int(getattr(P_encoder, name)) for name in encoder.COUNTS})
    return f"""## The paper's claims

The hardware model adds what the paper names as the cause of its steady-state error: motor friction
with exact stick, static F_s = {plant.F_s1:g}, {plant.F_s2:g} N m and Coulomb F_c = {plant.F_c1:g},
{plant.F_c2:g} N m (with k_tau = {plant.k_tau1:g} N m/A, the 0.12 A below which "the actuators are not able
to provoke any displacement"), and encoders of {", ".join(map(str, counts))} counts/rev between plant
and controller (`hw_c1` ... `hw_pi`; the PI-PBC estimates its velocities by backward difference of the
encoder's angles). Every verdict and number below is computed from the runs.

{claims_markdown(found.claims)}

A steady error is one of at least {claims.ERROR_TOL:g} rad that moved less than {claims.SETTLED:g} of itself
over the last {claims.DRIFT_WINDOW:g} s; oscillation is the links' travel beyond their net motion; chatter is
the total variation of i_m1 + i_m2 per second over the last 5 s.

### The hardware study

{found.runs_in_study} runs: encoder resolution x controller step x controller, friction on
(`hardware_study/summary.csv`). {engine_text(engine, found.runs_in_study)}

![chatter and final error against the step](hardware_study/{hardware.FIGURE})
"""
