"""A batch of runs of one system structure, through the compiled loop: their results as the master gives them.

:func:`simulate` takes resolved runs that share a schedule (the same system,
steps, algorithm, delays, timing and record; :func:`schedule_key`), traces
that schedule once, gives every run its own parameters, initial state and
noise seed, and returns one :class:`~orchestrator.cosim.results.Results` per
run, as :func:`orchestrator.cosim.runs.simulate` followed by
:func:`orchestrator.cosim.runs.measure` would: the status (diverged where and
why, in the master's words), the metrics, the master's description of the
run, and the table where one is kept.
"""
import functools
import importlib.metadata
import json
import time

import numpy as np
import pandas as pd

from fmus.controller.interface import ObserverOptions
from fmus.numerics import Tolerances
from fmus.plant import flexjoint
from fmus.sensor import encoder

from .. import registry
from ..cosim.resolve import with_own_models
from ..cosim.results import Results
from ..errors import FlexcosimError
from ..fmu.bundle import source_digest
from . import metrics, records, schedule, streams
from .support import refusal

_ROLES = ("plant", "controller", "sensor")


def schedule_key(resolved):
    """What the schedule of a run depends on: its raw scenario without the models' parameters.

    Parameters
    ----------
    resolved : Resolved

    Returns
    -------
    str
        Runs with the same key run through one schedule.
    """
    raw = {k: v for k, v in resolved.scenario.raw.items() if k not in ("sweep", "montecarlo", "name", "description")}
    for name in resolved.scenario.names:
        raw[name] = {k: v for k, v in raw[name].items() if k != "parameters"}
    return json.dumps(raw, sort_keys=True, default=str)


_TRACED = {}  # schedule key -> Schedule: a worker traces each schedule once, however many chunks it runs
_MAX_TRACED = 8


def _traced(key, resolved):
    if key not in _TRACED:
        if len(_TRACED) >= _MAX_TRACED:
            _TRACED.pop(next(iter(_TRACED)))
        _TRACED[key] = schedule.trace(resolved)
    return _TRACED[key]


def _roles(trace):
    """The component index of the plant, the controller and the sensor (-1 where there is none)."""
    kinds = [registry.model(m).kind for m in trace.models]
    return np.array([kinds.index(kind) if kind in kinds else -1 for kind in _ROLES], dtype=np.int64)


def _checks(trace, scenario):
    """Per component: which outputs are angles, where ``fault`` is, and the limit of its angles (the master's)."""
    width = max(len(registry.model(m).output_signals) for m in trace.models)
    rad, fault, limits = np.zeros((len(trace.models), width), dtype=np.bool_), [], []
    for c, (name, model) in enumerate(zip(trace.components, trace.models)):
        outputs = registry.model(model).output_signals
        rad[c, :len(outputs)] = [s.unit == "rad" for s in outputs]
        names = [s.name for s in outputs]
        fault.append(names.index("fault") if "fault" in names else -1)
        limits.append(scenario.state_limit if name == "controller" else scenario.divergence_limit)
    return rad, np.array(fault, dtype=np.int64), np.array(limits, dtype=np.float64)


def _plant(component):
    """The plant's records, its initial state and friction mode, as the FMU configures them."""
    P, tol = component.get(flexjoint.PlantParameters), component.get(Tolerances)
    x0 = component.get(flexjoint.InitialState).state(P)
    mode0 = flexjoint.settled_mode(P, x0, flexjoint.motor_torque(P, 0.0, 0.0), flexjoint.FREE)  # inputs at start
    return records.record(records.PlantRecord, P), records.record(records.ToleranceRecord, tol), x0, mode0


def _law(component):
    law = component.model.equations
    options = component.groups.get(ObserverOptions)
    return records.record(records.LawRecord, component.get(law.Parameters), *([options] if options else []))


def _inputs(runs, trace):
    """The compiled loop's per-run arguments, in numba's typed lists."""
    from numba.typed import List

    plant_c, controller_c, sensor_c = _roles(trace)
    names = trace.components
    plants, tolerances, x0, mode0, laws, encoders, words = List(), List(), [], [], List(), List(), List()
    default_encoder = encoder.EncoderParameters()
    for resolved in runs:
        P, tol, x, mode = _plant(resolved.component(names[plant_c]))
        plants.append(P)
        tolerances.append(tol)
        x0.append(x)
        mode0.append(mode)
        laws.append(_law(resolved.component(names[controller_c])))
        E = resolved.component(names[sensor_c]).get(encoder.EncoderParameters) if sensor_c >= 0 else default_encoder
        encoders.append(records.record(records.EncoderRecord, E))
        words.append(streams.seed_words(int(E.seed)))
    return plants, tolerances, np.array(x0, dtype=np.float64), np.array(mode0, dtype=np.float64), laws, encoders, words


def simulate(runs, tables=()):
    """Run resolved runs that share a schedule (:func:`schedule_key`) through the compiled loop.

    Parameters
    ----------
    runs : sequence of Resolved
        Their components are flexcosim's own models (see :func:`orchestrator.batch.support.refusal`).
    tables : collection of int
        The indices of the runs whose table is kept.

    Returns
    -------
    list of Results
        Per run: its status, ``info["metrics"]`` and ``info["q_ref"]``, the master's description and the
        batch's provenance; ``table`` None unless kept.

    Raises
    ------
    ValueError
        The runs do not share a schedule, or the batch engine does not run them.
    """
    from . import kernel

    first = runs[0]
    key = schedule_key(first)
    for resolved in runs:
        why = refusal(resolved)
        if why:
            raise ValueError(f"{resolved.scenario.source}: {why}")
        if schedule_key(resolved) != key:
            raise ValueError(f"{resolved.scenario.source}: its schedule differs from the batch's first run's")
    started = time.perf_counter()
    trace = _traced(key, first)
    roles = _roles(trace)
    rad, fault, limits = _checks(trace, first.scenario)
    plants, tolerances, x0, mode0, laws, encoders, words = _inputs(runs, trace)
    law_model = first.component(trace.components[roles[1]]).model
    law_code = list(records.LAWS).index(law_model.name)
    columns = list(trace.columns)
    kept_at = metrics.kept_columns(columns)
    state_at = np.array([columns.index(f"{trace.components[roles[1]]}.{s}") for s in law_model.states
                         if f"{trace.components[roles[1]]}.{s}" in columns], dtype=np.int64)
    kept_runs = sorted(set(tables))
    table = np.full((len(kept_runs), trace.rows, len(columns)), np.nan)
    table_row = np.full(len(runs), -1, dtype=np.int64)
    table_row[kept_runs] = np.arange(len(kept_runs))
    n = len(runs)
    status, values = np.zeros(n, dtype=np.int64), np.full((n, len(metrics.NAMES)), np.nan)
    stopped = np.zeros((n, 3), dtype=np.int64)
    checked, inputs = np.zeros((n, rad.shape[1])), np.zeros((n, 8))
    kernel.compiled(trace.ops, trace.refs, trace.floats, trace.slots, trace.rows, roles, rad, fault, limits, plants,
               tolerances, x0, mode0, law_code, laws, len(law_model.states), encoders, words, kept_at, state_at,
               table, table_row, status, values, stopped, checked, inputs)
    wall = (time.perf_counter() - started) / n
    return [_results(resolved, trace, k, status[k], values[k], stopped[k], checked[k], inputs[k], kept_at,
                     table[table_row[k]] if table_row[k] >= 0 else None, wall)
            for k, resolved in enumerate(runs)]


def _results(resolved, trace, k, status, values, stopped, checked, inputs, kept_at, table, wall):
    """One run's Results from the loop's outcome."""
    from . import kernel

    scenario, (op, component, rows) = resolved.scenario, stopped
    diverged_at, reason = None, ""
    if status == kernel.DIVERGED:
        count = trace.ops[op, 3]
        diverged_at = float(trace.floats[op])
        reason = trace.reason(component, checked[:count], inputs)
    elif status == kernel.FAILED:
        diverged_at = scenario.start_time + int(trace.grid[op]) * scenario.base_step
        name = trace.components[component]
        reason = (f"{name}: doStep over {trace.floats[op]!r} s failed: its integrator could not go on (the batch "
                  f"engine names no more; the FMU co-simulation of this run logs why)")
    frame = None
    if table is not None:
        times = trace.floats[trace.ops[:, 0] == schedule.RECORD][:rows]
        frame = pd.DataFrame(np.column_stack([times, table[:rows]]), columns=["time"] + list(trace.columns))
        frame.attrs["units"], frame.attrs["types"] = trace.info["units"], trace.info["types"]
    info = dict(trace.info, engine="batch", q_ref=list(resolved.set_point))
    info["metrics"] = metrics.as_dict(values, kept_at >= 0, status != kernel.COMPLETED, diverged_at)
    info.update(_provenance(resolved))
    return Results(scenario.name, frame, bool(status != kernel.COMPLETED), diverged_at, reason, wall, info)


@functools.lru_cache(maxsize=1)
def _versions():
    from ..cosim.provenance import versions

    return dict(versions(), numba=importlib.metadata.version("numba"))


@functools.lru_cache(maxsize=64)
def _digest(model, fmi):
    return source_digest(model, fmi)


def _provenance(resolved):
    """The batch's provenance of a run: versions, each model's FMU digest, every parameter it ran with."""
    scenario = resolved.scenario
    models, parameters = {}, {}
    for name in scenario.names:
        component = resolved.component(name)
        models[name] = dict(model=component.model.name, fmi_version=scenario.fmi_version,
                            digest=_digest(component.model.name, scenario.fmi_version))
        parameters[name] = {field: getattr(group, field) for group in component.groups.values()
                            for field in group.__dataclass_fields__}
    return dict(versions=_versions(), models=models, parameters=parameters, resolved_scenario=scenario.raw)


def simulate_one(resolved, fmu_dir=None, stop=None):
    """One run on the batch engine, its table kept: what :func:`orchestrator.cosim.runs.simulate` gives.

    Parameters
    ----------
    resolved : Resolved
    fmu_dir : path-like, optional
        Unused: the batch engine runs no FMU file.
    stop : StopRequest, optional
        Looked at when the run is done (the compiled loop runs a whole run at once).

    Returns
    -------
    Results

    Raises
    ------
    FlexcosimError
        The batch engine does not run the scenario (the message says why).
    Interrupted
        A stop signal arrived during the run.
    """
    resolved = with_own_models(resolved)  # e.g. an SSP archive's FMUs, built from these sources
    why = refusal(resolved)
    if why:
        raise FlexcosimError(f"{resolved.scenario.source}: --engine batch: {why}; run it with --engine fmu")
    [res] = simulate([resolved], tables=[0])
    if stop:
        stop.raise_if_set()
    return res
