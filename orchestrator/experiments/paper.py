"""``flexcosim paper``: the paper's experiments, the sampling study, and report.md with figures."""
from pathlib import Path

import pandas as pd

from . import runs, study
from ..analysis import sampled_data as analysis
from ..errors import FlexcosimError
from ..cosim.results import _atomic_write, ensure_folder
from ..cosim.resolve import resolve
from ..cosim.scenario import apply, expand, load, validate

EXPERIMENTS = ("paper_c1", "paper_c2", "paper_c3", "paper_int", "pi_pbc")
STUDY = "step_study"
_SHOWN = ("final_error_l1", "final_error_l2", "overshoot_l2", "settling_time_l2", "iae_l1", "iae_l2",
          "max_abs_i_m1", "max_abs_i_m2", "tv_i_m1", "tv_i_m2", "h_zeta_max_increase", "converging")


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
                                 spectral_radius_1ms=f"{a['spectral_radius']:.6f}",
                                 max_stable_step=a["max_stable_step"],
                                 decoupled=", ".join(a["decoupled_states"])))
    summary = runs.sweep(step_study, out / STUDY, fmu_dir, jobs, log)
    compared = study.compare(step_study, summary)
    bounds = study.limits(compared)
    probes = []
    for controller, method, step, base in study.probe_steps(step_study, bounds):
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
    _atomic_write(report, lambda h: h.write(_report(pd.DataFrame(rows), pd.DataFrame(analyses), compared,
                                                    bounds, probes)))
    return report


def _report(experiments, analyses, compared, bounds, probes):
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
                  "grid points), one more run probes the window at 1.1 x max_stable_step:\n\n" + _markdown(probes))
    return f"""# flexcosim: the paper's experiments, reproduced as FMI co-simulations

Plant `FlexJointPlant.fmu` and one controller FMU, run by flexcosim's master (fmpy, FMI 2.0
co-simulation, gauss-seidel: ideal sampler, zero-order hold, no computation delay). Set point
q* = (-1, 1) rad, zero initial state, 20 s, plant and controller at 1 ms, nominal model with the
appendix table's parameters, k_tau = 1 N m/A and the 1.2 A amplifier limit.

## The experiments

{_markdown(experiments)}

Errors are q_l(20 s) - q* [rad]; IAE in rad s; currents in A; `h_zeta_max_increase` is the largest
rise of H + H_c [J] (for Prop. 3, H_c adds Phi_sigma, which is not a Lyapunov function).

With the table's parameters joint 1 is slow: motor 1 is heavily damped (D_m1 = 8.4 N m s/rad) and
C1's slowest closed-loop mode is -0.043/s, a time constant of 23 s. After the paper's 20 s, link 1 is
still far from q* in every Prop. 2 case, while link 2 has settled. The nominal model has no stiction;
the paper's experiments saw a steady-state error, which it attributes to friction not in the model.

| run | positions | control signals |
|---|---|---|
{figures}

## Linear analysis at the set point

{_markdown(analyses)}

`max_stable_step` [s] is the largest controller step below which the sampled-data loop (plant with
zero-order hold, controller discretised as its FMU does it) is stable: first crossing of the
spectral radius over 1 on a log scan from 0.1 ms to 2 s, then bisection. Empty: stable on the whole scan.

## The sampling study

Controller steps from 1 ms to 1 s, observer states advanced by one Euler update per step (a digital
controller) or by RK4 sub-steps of the held continuous law. Observed: a run *converges* when its
command's activity (total variation of i_m) in the second half of the run is below 0.75 of the first
half's, with no divergence and finite controller states. Predicted: the spectral radius ρ(h) of the
sampled-data loop at that step is below 1.

{_markdown(grid)}

### Predicted against observed stability limits

{_markdown(bounds)}

On the grid, the first step at which a run stops converging must be the first step at which the
spectral radius reaches 1 (`agree`). {probe_text}

Prediction and observation agree on {int(compared['agree'].sum())} of {len(compared)} swept runs,
on every limit{'' if probes.empty else ' and on every probe'}: **{'yes' if agree_all else 'NO'}**.

The Euler observer is what limits a digital implementation. C1 loses stability at 14.8 ms, where
h R_cm (alpha_m beta_m + K_c) = 2 and x_cm's explicit Euler update itself becomes unstable.
Prop. 3, with its much slower R_cm, holds out to 44 ms. With RK4 sub-steps (the continuous law held
over the step), only the hold of the measurements degrades the loop, and the limits move to 0.34 s
(C1) and 0.61 s (Prop. 3). The radius is not monotonic in h, so the limit is the first crossing.

![metrics against the step](step_study/step_study_metrics.png)
"""
