"""The paper's experimental claims, tested on the nominal model and on the hardware model.

Each claim is checked from run results, never written by hand: the numbers
behind it, what the nominal model (``paper_*``) and the model with motor
friction and encoders (``hw_*``) show, and a verdict. The definitions:

==================  ==============================================================  =====
quantity            definition                                                      unit
==================  ==============================================================  =====
e_i(T)              q_l_i(T) - q*_i, the link error at the end of the run           rad
drift_i             |e_i(T) - e_i(T - DRIFT_WINDOW)|                                rad
steady error        |e_i(T)| >= ERROR_TOL and drift_i <= SETTLED * |e_i(T)|: an     -
                    error that the run has settled on, not a transient still moving
oscillation         sum over the links of TV(q_l_i) - |q_l_i(T) - q_l_i(0)|: the     rad
                    travel beyond the net motion
chatter             chatter_i_m1 + chatter_i_m2 (see orchestrator.cosim.metrics)    A/s
==================  ==============================================================  =====
"""
import math

import numpy as np

from ..cosim.metrics import LINKS

ERROR_TOL = 0.01  # [rad] an error below this counts as none (0.57 degrees)
DRIFT_WINDOW = 5.0  # [s]
SETTLED = 0.05  # an error that moved less than this fraction of itself over DRIFT_WINDOW has settled
REMOVED = 0.1  # Prop. 3 removes the error when its largest error is below this fraction of Prop. 2's
CHATTERS = 10.0  # the PI-PBC chatters when its chatter exceeds this multiple of the position-only law's
PROP2 = ("c1", "c2", "c3")
ALPHA_L = {"c1": 0.8, "c2": 0.2, "c3": 0.0}  # table acase: alpha_l of each case


def link_errors(res, q_ref):
    """``[(e_i(T), drift_i)]`` of both links (see the module notes)."""
    table = res.table
    t = table["time"].to_numpy()
    earlier = t >= t[-1] - DRIFT_WINDOW
    out = []
    for column, target in zip(LINKS, q_ref):
        e = table[column].to_numpy() - target
        out.append((float(e[-1]), float(abs(e[-1] - e[earlier][0]))))
    return out


def steady_error(errors):
    """True if a link has an error of at least ERROR_TOL that has settled."""
    return any(abs(e) >= ERROR_TOL and drift <= SETTLED * abs(e) for e, drift in errors)


def oscillation(res):
    """Travel of the links beyond their net motion [rad] (see the module notes)."""
    total = 0.0
    for column in LINKS:
        q = res.table[column].to_numpy()
        total += float(np.abs(np.diff(q)).sum() - abs(q[-1] - q[0]))
    return total


def _errors_text(errors):
    return ", ".join(f"e_l{i} = {e:+.3g} (drift {d:.2g})" for i, (e, d) in enumerate(errors, start=1))


def _verdict(flags):
    return "holds" if all(flags) else "partly" if any(flags) else "does not hold"


def _per_model(runs, judge):
    """``{"nominal": judge(run), "hardware": judge(run)}``, ``run(case)`` giving that model's run of a case."""
    return {model: judge(lambda case, prefix=prefix: runs[f"{prefix}_{case}"])
            for model, prefix in (("nominal", "paper"), ("hardware", "hw"))}


def _steady_claim(runs, q_ref):
    def judge(run):
        errors = {case: link_errors(run(case), q_ref) for case in PROP2}
        flags = [steady_error(errors[case]) for case in PROP2]
        return _verdict(flags), "; ".join(f"{case.upper()}: {_errors_text(errors[case])}" for case in PROP2)

    shown = _per_model(runs, judge)
    why = ("" if shown["nominal"][0] == "holds" else
           "The nominal model is asymptotically stable at q* and has no term that holds a motor: whatever error is "
           "left at T is a transient still moving (C1's slowest mode is slow), not a steady state. With "
           "stiction, a motor whose other torques stay within F_s does not move at all, so the error freezes.")
    return dict(claim="steady-state error in every Prop. 2 case",
                quote="The existence of steady state error can be observed for all the cases.",
                nominal=shown["nominal"], hardware=shown["hardware"], why=why)


def _monotone(values):
    """+1 if strictly increasing, -1 if strictly decreasing, 0 otherwise."""
    steps = np.sign(np.diff(values))
    return int(steps[0]) if len(steps) and np.all(steps == steps[0]) and steps[0] != 0 else 0


def _trade_off_claim(runs, q_ref):
    order = sorted(PROP2, key=ALPHA_L.get)  # alpha_l increasing: C3, C2, C1

    def judge(run):
        osc = [oscillation(run(case)) for case in order]
        err = [math.hypot(*(e for e, _ in link_errors(run(case), q_ref))) for case in order]
        flags = [_monotone(osc) == -1, _monotone(err) == 1]
        return _verdict(flags), "; ".join(f"alpha_l = {ALPHA_L[c]:g} ({c.upper()}): oscillation {o:.3g} rad, "
                                          f"|e(T)| = {e:.3g} rad" for c, o, e in zip(order, osc, err))

    shown = _per_model(runs, judge)
    return dict(claim="more link damping alpha_l: fewer oscillations, larger error",
                quote="There exists a trade off between the damping injected to the links and the magnitude of the "
                      "steady state error.",
                nominal=shown["nominal"], hardware=shown["hardware"],
                why="Holds means both: the oscillation falls and |e(T)| grows as alpha_l grows; partly, one of them.")


def _prop3_claim(runs, q_ref):
    def judge(run):
        errors = link_errors(run("int"), q_ref)
        e_int = max(abs(e) for e, _ in errors)
        e_prop2 = min(max(abs(e) for e, _ in link_errors(run(c), q_ref)) for c in PROP2)
        flags = [e_int < ERROR_TOL or e_int < REMOVED * e_prop2, e_int < e_prop2]
        return _verdict(flags), (f"Prop. 3: {_errors_text(errors)}, max {e_int:.3g} rad; the best Prop. 2 case: "
                                 f"max {e_prop2:.3g} rad")

    shown = _per_model(runs, judge)
    why = ("" if shown["hardware"][0] == "holds" and shown["nominal"][0] == "holds" else
           "An error that still drifts at T is a transient of a slow mode, which a longer run would shrink. "
           "What stays: sigma's law d(sigma)/dt = alpha_s beta_s sech^2(beta_s sigma) (q_m - q*) - K_sigma sigma "
           "leaks. For a constant error it settles where K_sigma sigma equals the drive, so the extra command "
           "alpha_s tanh(beta_s sigma) stays below alpha_s and finite: sigma is a filtered error, not a pure "
           "integral, and a stuck motor that needs more than that keeps its error.")
    return dict(claim="Prop. 3 removes the steady-state error",
                quote="the error of the final position with respect to the desired reference is almost zero",
                nominal=shown["nominal"], hardware=shown["hardware"], why=why)


def _chatter(res):
    m = res.info["metrics"]
    return m["chatter_i_m1"] + m["chatter_i_m2"]


def _encoder_claim(runs):
    position_only, velocity = runs["hw_c1"], runs["hw_pi"]
    c_pos, c_vel = _chatter(position_only), _chatter(velocity)
    flags = [not position_only.diverged and bool(position_only.info["metrics"]["converging"]),
             c_vel > CHATTERS * c_pos]
    text = (f"SatPbc C1 behind the encoder: chatter {c_pos:.3g} A/s, {position_only.status}; PI-PBC on differenced "
            f"counts: chatter {c_vel:.3g} A/s ({c_vel / c_pos if c_pos else math.inf:.3g} x)")
    return dict(claim="position-only control works from encoder counts; the PI-PBC on differenced counts chatters",
                quote="the controller can be implemented without the necessity of filters or observers that "
                      "estimate the velocities",
                nominal=("not tested", "the nominal runs measure exact angles and rates"),
                hardware=(_verdict(flags), text),
                why="Holds means both: the position-only loop settles, and the PI-PBC's chatter exceeds "
                    f"{CHATTERS:g} x its own.")


def claims(runs, q_ref):
    """The claims table, one dict per claim.

    Parameters
    ----------
    runs : dict
        Run name -> :class:`~orchestrator.cosim.results.Results` with its metrics in
        ``info["metrics"]``, for ``paper_c1 paper_c2 paper_c3 paper_int`` (nominal model) and
        ``hw_c1 hw_c2 hw_c3 hw_int hw_pi`` (friction and encoders).
    q_ref : sequence of float
        The set point q* [rad] shared by the runs.

    Returns
    -------
    list of dict
        ``claim``, ``quote``, ``nominal`` and ``hardware`` (each ``(verdict, numbers)``), ``why``.
    """
    return [_steady_claim(runs, q_ref), _trade_off_claim(runs, q_ref), _prop3_claim(runs, q_ref),
            _encoder_claim(runs)]
