"""FMI cross-check bundles: each FMU with an input file, a reference result and its options.

Layout per model (as the FMI cross-check repository has it)::

    <Model>/<Model>.fmu  <Model>_in.csv  <Model>_ref.csv  <Model>_ref.opt  README.md

The reference is made without FMI: scipy's DOP853 (rtol 1e-12) integrates
the FMU's own equation functions (a sensor's are evaluated: it has no
dynamics). It follows the sampling of a co-simulation importer such as fmpy:
at every communication point t_k the input, linearly interpolated from
``_in.csv``, is held over [t_k, t_k + StepSize); the outputs recorded at
t_{k+1} are computed after that step, so the feedthrough outputs (``tau_*``,
``i_m*``, a sensor's measurements) at t_{k+1} still see the input held from t_k.
"""

import shutil

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from fmus.controller import interface
from fmus.plant import flexjoint
from fmus.sensor import encoder
from fmus.signals import TRUE_SUFFIX, names

from .. import registry
from ..cosim.results import ensure_folder
from ..fmu.build import build_all
from ..storage import atomic_write

OPTIONS = dict(StartTime=0.0, StopTime=10.0, StepSize=0.01, RelTol=1e-6)


def _swinging_robot(t):
    """The angles and rates of a smoothly swinging robot at times ``t``, by signal name."""
    q = {"q_l1": -1.0 + np.cos(0.5 * t), "q_l2": 1.0 - np.exp(-0.3 * t) * np.cos(t),
         "q_m1": -1.0 + 1.1 * np.cos(0.5 * t), "q_m2": 1.0 - np.exp(-0.3 * t) * np.cos(1.2 * t)}
    dq = {"dq_l1": -0.5 * np.sin(0.5 * t), "dq_l2": np.exp(-0.3 * t) * (0.3 * np.cos(t) + np.sin(t)),
          "dq_m1": -0.55 * np.sin(0.5 * t), "dq_m2": np.exp(-0.3 * t) * (0.3 * np.cos(1.2 * t) + 1.2 * np.sin(1.2 * t))}
    return {**q, **dq}


def _inputs(model, t):
    """Smooth test inputs: currents beyond the 1.2 A limit for the plant, a swinging robot for the others."""
    entry = registry.model(model)
    if entry.kind == "plant":
        return {"i_m1": 1.5 * np.sin(0.8 * t), "i_m2": 0.8 * np.cos(1.3 * t)}
    robot = _swinging_robot(t)
    if entry.kind == "sensor":  # its inputs are the true angles: q_l1_true <- q_l1, ...
        return {s.name: robot[s.name.removesuffix(TRUE_SUFFIX)] for s in encoder.INPUTS}
    return {name: robot[name] for name in entry.equations.INPUTS}


def _plant_reference(grid, u):
    P = flexjoint.PlantParameters()
    x, rows = np.zeros(8), []
    for k, t in enumerate(grid):
        rows.append([t, *flexjoint.outputs(P, list(x), u[max(k - 1, 0)])])
        if k + 1 < len(grid):
            tau = flexjoint.motor_torque(P, *u[k])
            sol = solve_ivp(lambda _, z: flexjoint.derivatives(P, list(z), tau), (t, grid[k + 1]), x,
                            method="DOP853", rtol=1e-12, atol=1e-14)
            x = sol.y[:, -1]
    return pd.DataFrame(rows, columns=["time", *names(flexjoint.OUTPUTS)])


def _controller_reference(model, grid, y):
    law = registry.model(model).equations
    P = law.Parameters()
    x_c, rows = np.zeros(len(law.STATES)), []
    for k, t in enumerate(grid):
        held = list(y[max(k - 1, 0)])
        xs = list(x_c)
        rows.append([t, *interface.outputs(law, P, xs, held)])
        if k + 1 < len(grid) and law.STATES:
            now = list(y[k])
            sol = solve_ivp(lambda _, z: law.state_derivative(P, list(z), now), (t, grid[k + 1]), x_c,
                            method="DOP853", rtol=1e-12, atol=1e-14)
            x_c = sol.y[:, -1]
    return pd.DataFrame(rows, columns=["time", *names(interface.output_signals(law))])


def _sensor_reference(grid, q):
    P, q = encoder.EncoderParameters(), q.tolist()  # Python floats, as the FMU computes with
    rng, rows = encoder.noise_generator(P.seed), []
    for k, t in enumerate(grid):  # n_0 at the initialisation, then one sample per step; the start is q(t_0)
        rows.append([t, *encoder.outputs(P, q[max(k - 1, 0)], q[0], encoder.standard_normals(rng))])
    return pd.DataFrame(rows, columns=["time", *names(encoder.OUTPUTS)])


def reference(model, options=OPTIONS):
    """``(inputs, reference)`` DataFrames of one model.

    The model runs with its default parameters from a zero state, sampled as
    the module docstring describes: on the grid t_k = StartTime + k StepSize,
    the input of t_k is held over [t_k, t_{k+1}) and the outputs at t_{k+1}
    see it.

    Parameters
    ----------
    model : str
        A model name of :data:`orchestrator.registry.MODELS`.
    options : dict
        ``StartTime``, ``StopTime`` and ``StepSize`` [s] (``RelTol`` is only
        written to the ``.opt`` file by :func:`write`).

    Returns
    -------
    inputs : pandas.DataFrame
        ``time`` [s] and the model's inputs on the grid: the current commands
        ``i_m1``, ``i_m2`` [A] for the plant (``i_m1`` exceeds the 1.2 A
        limit), the measurements of ``law.INPUTS`` of a swinging robot for a
        controller, that robot's true angles ``q_*_true`` for the Encoder.
    reference : pandas.DataFrame
        ``time`` and every output of the model in the FMU's order (named
        without prefix) on the same grid.
    """
    n = int(round((options["StopTime"] - options["StartTime"]) / options["StepSize"]))
    grid = options["StartTime"] + np.arange(n + 1) * options["StepSize"]
    inputs = pd.DataFrame({"time": grid, **_inputs(model, grid)})
    values = inputs.drop(columns="time").to_numpy()
    kind = registry.model(model).kind
    if kind == "plant":
        return inputs, _plant_reference(grid, values)
    if kind == "sensor":
        return inputs, _sensor_reference(grid, values)
    return inputs, _controller_reference(model, grid, values)


#: Per kind of model: how its reference was made, and a note on it, for the bundle's README.
_METHODS = {
    "plant": ("integrated by scipy's DOP853 with rtol 1e-12, atol 1e-14", ""),
    "controller": ("integrated by scipy's DOP853 with rtol 1e-12, atol 1e-14",
                   ('Controller states are integrated as the continuous ODE; the FMU\'s default\n'
                    '`observer_method = "rk4"` with 1 ms sub-steps agrees with it to about 1e-7.\n')),
    "sensor": ("evaluated at each communication point (it has no dynamics)",
               (f"It runs with its default parameters: {encoder.QUANSER_COUNTS:g} counts per revolution,\n"
                "counting from the input at t_0, no noise and no offset.\n")),
}
_README = """# Cross-check bundle: {model}

- `{model}.fmu`: the FMU (FMI 2.0 co-simulation, built by flexcosim from its stdlib-only sources).
- `{model}_in.csv`: the input signals, sampled every {step} s (interpolate linearly).
- `{model}_ref.opt`: StartTime, StopTime, StepSize (the communication step) and RelTol.
- `{model}_ref.csv`: the reference result.

How the reference was made: without FMI, from the same equation functions that the FMU runs
(flexcosim's `fmus` package), {method}. At every
communication point t_k the input, linearly interpolated from `_in.csv`, is held until t_k +
StepSize; the outputs at t_{{k+1}} are recorded after that step, so direct-feedthrough outputs
(`tau_*`, `i_m*`, `H_c`, the Encoder's angles) at t_{{k+1}} are computed with the input held from t_k.
{note}
Reproduce: `fmpy simulate {model}.fmu --input-file {model}_in.csv --output-interval {step}
--stop-time {stop}`, then compare with `fmpy.util.validate_result`.
"""


def write(out, fmu_dir="build/fmus", options=OPTIONS):
    """Write one bundle folder per model into ``out``; return their paths.

    Each ``out/<Model>/`` gets the FMU, ``<Model>_in.csv`` and
    ``<Model>_ref.csv`` (17 significant digits), ``<Model>_ref.opt``
    (``key,value`` lines of ``options``) and a ``README.md``.

    Parameters
    ----------
    out : path-like
        The folder of the bundles (created if missing).
    fmu_dir : path-like
        Where flexcosim's own FMUs are built (built there if missing or stale).
    options : dict
        ``StartTime``, ``StopTime``, ``StepSize`` [s] and ``RelTol``, as
        :data:`OPTIONS`.

    Returns
    -------
    dict
        Model name -> :class:`pathlib.Path` of its bundle folder.

    Raises
    ------
    FlexcosimError
        A folder cannot be created, or an FMU cannot be built
        (:class:`~orchestrator.fmu.bundle.BuildError`).
    """
    out = ensure_folder(out)
    folders = {}
    for model, path in build_all(fmu_dir).items():
        folder = ensure_folder(out / model)
        shutil.copy2(path, folder / f"{model}.fmu")
        inputs, ref = reference(model, options)
        atomic_write(folder / f"{model}_in.csv", lambda h: inputs.to_csv(h, index=False))
        atomic_write(folder / f"{model}_ref.csv", lambda h: ref.to_csv(h, index=False))
        atomic_write(folder / f"{model}_ref.opt",
                      lambda h: h.write("".join(f"{k},{v!r}\n" for k, v in options.items())))
        method, note = _METHODS[registry.model(model).kind]
        (folder / "README.md").write_text(_README.format(model=model, step=options["StepSize"],
                                                         stop=options["StopTime"], method=method, note=note))
        folders[model] = folder
    return folders



