"""Scenario files: TOML in, a validated frozen :class:`Scenario` out.

Schema (every key is checked; unknown keys are errors)::

    name = "paper_c1"              # required; also the name of the CSV
    stop_time = 20.0               # required: the end time [s] as in FMI, > start_time
    start_time = 0.0               # optional [s]
    fmi_version = 2                # optional: 2 (build/fmus) or 3 (build/fmus/fmi3, pythonfmu3)
    output_interval = 0.001        # optional [s], a multiple of the smallest step (default: that step)
                                   # stop_time - start_time must be a whole number of smallest steps;
                                   # a component whose step does not divide it has a shorter last step
    description = "..."            # optional

    [plant]                        # a component: any top-level table with an fmu key, named by its key
    fmu = "FlexJointPlant"         # a model of `flexcosim build`, or a path to a .fmu file
                                   # (relative to the scenario file)
    step = 0.001                   # communication step [s], > 0, a whole multiple of the smallest
    [plant.parameters]             # optional: FMU parameter values, checked against the FMU
    i_max1 = 1.2                   # a TOML inf or nan is passed on to the parameter checks

    [controller]                   # the components plant and controller are the experiments' roles
    fmu = "SatPbc"
    step = 0.001
    [controller.timing]            # optional: the sampler of a real digital controller (README)
    computation_delay = 0.5        # d in [0, 1): outputs take effect d steps after their sample
    jitter = 0.1                   # J in [0, 1 - d): sample k at t_k + e_k step, e_k uniform in [0, J)
    drop_probability = 0.01        # p in [0, 1): a dropped sample holds the previous outputs
    seed = 1                       # integer >= 0

    [master]                       # optional
    algorithm = "gauss-seidel"     # or "jacobi"
    delay_steps = 0                # integer >= 0: the delay of the connections from controller
    divergence_limit = 100.0       # |q| beyond this [rad] stops the run as diverged
    state_limit = 100.0            # a controller state (in rad) beyond this stops the run as a runaway
    max_result_bytes = 4294967296  # a run whose table (rows x columns x 8 bytes) would exceed this
                                   # is refused before it starts (default 4 GiB)

    connections = [                # optional; default: every input from the output of its name
        "plant.q_l1 -> encoder.q_l1_true",                      # one output to one input
        "encoder -> controller",                                # every input of controller by name
        { from = "controller", to = "plant", delay_steps = 1 }, # delay in the source's steps
        { from = "counter.n", to = "gain.u", convert = true },  # a type conversion, e.g. Integer
    ]                              # to Real (docs/fmus-from-other-tools.md); ([[connections]]
                                   # tables with from and to work too)
    record = ["plant", "controller.i_m1"]   # optional: columns (a component: all its outputs;
                                            # default: every output of every component)

    [sweep]                        # optional: lists over dotted keys, run as their product
    "controller.step" = [0.001, 0.01]
    "controller.parameters.observer_method" = ["euler", "rk4"]
    [[sweep.resolution]]           # a bundle axis: each entry sets its keys together (first, before
    label = "1024 counts/rev"      # the plain keys; a key may be a whole component table), and its
    "encoder.parameters.counts_q_l1" = 1024   # label names it in the summary

    [montecarlo]                   # optional (not with [sweep]): distributions of numeric dotted keys
    sampling = "lhs"               # "random" (default), "sobol" or "lhs" (scipy.stats.qmc)
    seed = 1                       # optional: the default of --seed (integer >= 0)
    samples = 100                  # optional: the default of --samples (integer >= 1)
    block = 64                     # lhs only: samples per Latin hypercube (default 64)
    "plant.parameters.D_m1" = { normal = [8.435, 0.84] }        # mean, standard deviation
    "plant.parameters.k_s1" = { uniform = [8.0, 10.0] }         # lower, upper
    "plant.parameters.I_m1" = { lognormal = [-1.53, 0.1] }      # mu, sigma of ln(value)
    "plant.parameters.D_l1" = { truncnormal = [0.038, 0.0038] } # mean, std; truncated at 0, keeping
                                   # the mean's sign, or at lower = ..., upper = ... when given

Errors are collected, not raised one by one: :class:`ScenarioError` lists
every problem, each naming the file and the key.
"""
import dataclasses
import difflib
import itertools
import math
import re
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ..errors import ScenarioError
from . import schema
from .overrides import apply, parse_assignment

ALGORITHMS = ("gauss-seidel", "jacobi")
MAX_RESULT_BYTES = 4 * 2**30
_MAX_STEPS = 2**53  # beyond this a float step index no longer counts exactly
#: The keys of a scenario that are not components.
TOP_KEYS = ("name", "description", "stop_time", "start_time", "output_interval", "fmi_version", "master",
            "connections", "record", "sweep", "montecarlo")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``source`` is the file it came from (for messages and paths).

    ``components`` holds ``(name, Component)`` pairs in the order of the file; ``connections``
    is empty when the scenario gives none (outputs then feed the inputs of the same name).
    """

    name: str
    stop_time: float
    components: tuple
    algorithm: str = "gauss-seidel"
    delay_steps: int = 0
    divergence_limit: float = 100.0
    state_limit: float = 100.0
    max_result_bytes: float = MAX_RESULT_BYTES
    start_time: float = 0.0
    output_interval: float | None = None
    description: str = ""
    fmi_version: int = 2
    connections: tuple = ()
    record: tuple | None = None  # ((component, variable or None), ...); None: every output
    sweep: tuple = ()  # ((dotted key, (values...)), ...)
    montecarlo: schema.MonteCarlo | None = None  # the [montecarlo] table, if any
    source: str = "<scenario>"
    raw: Any = dataclasses.field(default=None, repr=False, compare=False)

    def component(self, name):
        """The :class:`Component` called ``name`` (KeyError if there is none)."""
        return dict(self.components)[name]

    @property
    def names(self):
        """The components' names, in the order of the file."""
        return tuple(name for name, _ in self.components)

    @property
    def plant(self):
        """The component ``plant``, or None."""
        return dict(self.components).get("plant")

    @property
    def controller(self):
        """The component ``controller``, or None."""
        return dict(self.components).get("controller")

    @property
    def base_step(self):
        """h, the smallest communication step [s]: every step is a whole multiple of it."""
        return min(c.step for _, c in self.components)

    @property
    def base_steps(self):
        """Number of base steps from start_time to stop_time (validated to be whole)."""
        return int(round((self.stop_time - self.start_time) / self.base_step))

    def multiple(self, name):
        """n = step / base_step of component ``name`` (validated to be an integer)."""
        return int(round(self.component(name).step / self.base_step))

    def fmu_path(self, name, fmu_dir):
        """The .fmu file of component ``name``: a path (relative to the scenario file) or a built model."""
        value = self.component(name).fmu
        if value.endswith(".fmu"):
            path = Path(value)
            return path if path.is_absolute() else Path(self.source).parent / path
        return self.model_dir(fmu_dir) / f"{value}.fmu"

    def model_dir(self, fmu_dir):
        """Where flexcosim's own models of this scenario's FMI version are built."""
        return Path(fmu_dir) if self.fmi_version == 2 else Path(fmu_dir) / f"fmi{self.fmi_version}"


def _whole(ratio):
    """True when ``ratio`` is an integer >= 1 up to rounding (False for inf and nan)."""
    return math.isfinite(ratio) and round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio


_DOTTED = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


def _bundles(check, key, values):
    """A bundle axis: tables that each set several dotted keys together, named by their ``label``."""
    labels = []
    for i, bundle in enumerate(values):
        where = f"sweep.{key}[{i}]"
        label = bundle.get("label")
        if not isinstance(label, str) or not label:
            check.problem(f"{where}.label", "is required: a non-empty string naming this entry in the summary")
        elif label in labels:
            check.problem(f"{where}.label", f"{label!r} names an earlier entry too")
        labels.append(label)
        for dotted in bundle:
            if dotted != "label" and (not _DOTTED.fullmatch(dotted) or dotted.startswith(("sweep", "name"))):
                check.problem(f"{where}.{dotted}", "must be a dotted key of the scenario that can be swept")
    return tuple(dict(b) for b in values)


def _sweep(check, data):
    data = check.table(data, "sweep", allowed=list(data) if isinstance(data, dict) else ())
    out = []
    for key, values in data.items():
        if not isinstance(values, list) or not values:
            check.problem(f"sweep.{key}", f"must be a non-empty array, got {values!r}")
            continue
        if key.startswith("sweep") or key == "name":
            check.problem(f"sweep.{key}", "cannot be swept")
            continue
        bundled = [isinstance(v, dict) for v in values]
        if any(bundled) and not all(bundled):
            check.problem(f"sweep.{key}", "must hold values or tables ([[sweep.<axis>]] entries), not both")
            continue
        out.append((key, _bundles(check, key, values) if all(bundled) else tuple(values)))
    return tuple(out)


def swept_keys(sweep):
    """Every dotted key a sweep sets: its plain keys and the keys inside its bundle axes.

    Parameters
    ----------
    sweep : tuple
        :attr:`Scenario.sweep`.

    Returns
    -------
    set of str
    """
    keys = set()
    for key, values in sweep:
        if values and isinstance(values[0], dict):
            keys.update(k for bundle in values for k in bundle if k != "label")
        else:
            keys.add(key)
    return keys


def validate(raw, source="<scenario>"):
    """Validate a raw scenario dict; raise ScenarioError listing every problem.

    Parameters
    ----------
    raw : dict
        The scenario as parsed from TOML (see the module notes for the schema),
        possibly with overrides applied by :func:`apply`.
    source : str or path-like
        Where the scenario came from (a file, a sweep run); it prefixes every
        problem and becomes :attr:`Scenario.source`, against which relative
        ``.fmu`` paths are resolved.

    Returns
    -------
    Scenario
        The frozen, validated scenario; ``raw`` is kept as its ``raw``.

    Raises
    ------
    ScenarioError
        Every problem found, each naming the source and the dotted key: an
        unknown or missing key, a value of the wrong type or range, a
        ``stop_time`` [s] not after ``start_time`` [s] or not a whole number of
        plant steps, a ``controller.step`` [s] that is not an integer multiple
        of ``plant.step`` [s], and so on.
    """
    check = schema.Checker(source)
    if not isinstance(raw, dict):
        raise ScenarioError([f"{source}: must be a table, got {type(raw).__name__}"])
    components, reported = _components(check, raw)
    raw = check.table(raw, "", TOP_KEYS + tuple(name for name, _ in components) + tuple(reported),
                      required=("name", "stop_time"))
    name = check.string(raw, "name", "name", default="scenario")
    if name and not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name):
        check.problem("name", f"may hold only letters, digits, '_', '.', '-', and not start with '.' or '-' "
                              f"(it names files), got {name!r}")
    stop_time = check.number(raw, "stop_time", "stop_time")
    start_time = check.number(raw, "start_time", "start_time", default=0.0)
    if stop_time is not None and stop_time <= start_time:
        check.problem("stop_time", f"must be > {start_time!r} s, the start_time (stop_time is the end time, "
                                   f"not a duration), got {stop_time!r} s")
        stop_time = None
    master = check.table(raw.get("master", {}), "master",
                         ("algorithm", "delay_steps", "divergence_limit", "state_limit", "max_result_bytes"))
    algorithm = check.string(master, "algorithm", "master.algorithm", default="gauss-seidel")
    if algorithm not in ALGORITHMS:
        check.problem("master.algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    delay = check.integer(master, "delay_steps", "master.delay_steps")
    limit = check.number(master, "divergence_limit", "master.divergence_limit", positive=True, default=100.0)
    state_limit = check.number(master, "state_limit", "master.state_limit", positive=True, default=100.0)
    max_bytes = check.number(master, "max_result_bytes", "master.max_result_bytes", positive=True,
                             default=MAX_RESULT_BYTES)
    output_interval = check.number(raw, "output_interval", "output_interval", positive=True)
    _check_grid(check, components, start_time, stop_time, output_interval)
    fmi_version = raw.get("fmi_version", 2)
    if fmi_version not in (2, 3) or isinstance(fmi_version, bool):
        check.problem("fmi_version", f"must be 2 or 3, got {fmi_version!r}")
    names = [n for n, _ in components]
    connections = schema.connections(check, raw.get("connections", []), names)
    record = schema.record(check, raw["record"], names) if "record" in raw else None
    sweep = _sweep(check, raw.get("sweep", {}))
    montecarlo = schema.montecarlo(check, raw["montecarlo"], raw) if "montecarlo" in raw else None
    if "montecarlo" in raw and "sweep" in raw:
        check.problem("montecarlo", "a scenario has [sweep] or [montecarlo], not both: sample each point of the "
                                    "sweep as its own scenario (flexcosim montecarlo --set KEY=VALUE)")
    if check.problems:
        raise ScenarioError(check.problems)
    return Scenario(name=name, stop_time=stop_time, start_time=start_time, components=tuple(components),
                    algorithm=algorithm, delay_steps=delay, divergence_limit=limit, state_limit=state_limit,
                    max_result_bytes=max_bytes,
                    output_interval=output_interval, description=raw.get("description", ""), fmi_version=fmi_version,
                    connections=connections, record=record, sweep=sweep, montecarlo=montecarlo, source=str(source),
                    raw=raw)


def _components(check, raw):
    """Every top-level table that is not a key of the schema is a component, named by its key."""
    out, reported = [], []
    named = [k for k, v in raw.items() if k not in TOP_KEYS and isinstance(v, dict) and "fmu" in v]
    for key, value in raw.items():
        if key in TOP_KEYS or not isinstance(value, dict):
            continue  # an unknown non-table key is reported as an unknown key
        # a table without fmu whose name is near a schema key or a component is a typo (a --set one too)
        close = "fmu" not in value and difflib.get_close_matches(key, TOP_KEYS + tuple(n for n in named if n != key),
                                                                 n=1, cutoff=0.75)
        if close:
            check.problem(key, f"unknown key (did you mean {close[0]!r}?); a component table needs an fmu key")
            reported.append(key)
            continue
        if not schema.NAME.fullmatch(key):
            check.problem(key, "a component's name must be a letter or '_' and then letters, digits or '_'")
            reported.append(key)
            continue
        out.append((key, schema.component(check, value, key)))
    if not out:
        check.problem("plant", "is required: a scenario needs at least one component table, "
                               "e.g. [plant] and [controller] with fmu and step")
    return out, reported


def _check_grid(check, components, start_time, stop_time, output_interval):
    """Every step a whole multiple of the smallest; the run and the output interval whole base steps."""
    steps = [(n, c.step) for n, c in components if c.step]
    if len(steps) < len(components) or not steps:
        return
    base_name, h = min(steps, key=lambda item: item[1])
    what = f"{base_name}.step = {h:g} s"
    for name, step in steps:
        if not _whole(step / h):
            check.problem(f"{name}.step", f"must be an integer multiple N >= 1 of {what} "
                                          f"(got ratio {step / h:.9g})")
    if output_interval is not None and not _whole(output_interval / h):
        check.problem("output_interval", f"must be an integer multiple of {what}, got {output_interval!r} s")
    count = None if stop_time is None else (stop_time - start_time) / h
    if count is not None and count > _MAX_STEPS:
        check.problem("stop_time", f"from start_time = {start_time:g} s to {stop_time:g} s is {count:.3g} "
                                   f"{base_name} steps of {h:g} s, more than the 2**53 that can be counted")
    elif count is not None and not _whole(count):
        check.problem("stop_time", f"must be a whole number of {base_name} steps ({h:g} s) after "
                                   f"start_time = {start_time:g} s, got {stop_time:g} s")


def load(path, overrides=()):
    """Read, override (``--set`` strings) and validate a scenario TOML file.

    Parameters
    ----------
    path : path-like
        The scenario TOML file (an SSP archive: :func:`orchestrator.interop.sources.load`).
    overrides : iterable of str
        ``KEY=VALUE`` strings as given to ``--set`` (see :func:`parse_assignment`),
        applied in order before validation.

    Returns
    -------
    Scenario
        The validated scenario, with ``source`` set to ``path``.

    Raises
    ------
    ScenarioError
        The file is missing, unreadable or not valid TOML, or as :func:`from_raw`.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError([f"{path}: no such scenario file"]) from None
    except (OSError, UnicodeDecodeError) as error:
        raise ScenarioError([f"{path}: cannot read: {error}"]) from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError([f"{path}: not valid TOML: {error}"]) from None
    return from_raw(raw, path, overrides)


def from_raw(raw, path, overrides=()):
    """Override (``--set`` strings) and validate the raw scenario that a file parsed to.

    Parameters
    ----------
    raw : dict
        The parsed file.
    path : path-like
        The file, which the scenario's ``source`` and every message name.
    overrides : iterable of str
        ``KEY=VALUE`` strings as given to ``--set``, applied in order before validation.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        An override is malformed, sets a key below a non-table or sets a key
        that the ``[sweep]`` or the ``[montecarlo]`` table sets in every run; or
        the overridden scenario is invalid (every problem listed).
    """
    path = Path(path)
    keys = []
    for text in overrides:
        key, value = parse_assignment(text)
        raw = apply(raw, key, value, source=path)
        keys.append(key)
    scenario = validate(raw, path)
    swept = [key for key in keys if key in swept_keys(scenario.sweep)]
    if swept:  # the sweep would set them again in every run: the override would do nothing
        raise ScenarioError([f"{path}: --set {key}: this key is swept ([sweep] sets it in every run); change "
                             f"its values in the scenario's [sweep] table instead" for key in swept])
    sampled = [key for key in keys if scenario.montecarlo and key in scenario.montecarlo.keys]
    if sampled:
        raise ScenarioError([f"{path}: --set {key}: this key is sampled ([montecarlo] sets it in every sample); "
                             f"change its distribution in the scenario's [montecarlo] table instead"
                             for key in sampled])
    return scenario


def expand(scenario):
    """The runs of a scenario's sweep: ``[(values dict, Scenario), ...]`` in product order.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario, with or without a ``[sweep]`` table.

    Returns
    -------
    list of (dict, Scenario)
        For each point of the product of the swept lists (last key varying
        fastest): the swept dotted keys and their values, and the validated
        scenario of that run, named ``<name>-000``, ``<name>-001``, ...
        Without a sweep, the single pair ``({}, scenario)``.

    Raises
    ------
    ScenarioError
        A combination of swept values that makes the scenario invalid (raised
        by :func:`validate` or :func:`apply`, naming the sweep run).
    """
    if not scenario.sweep:
        return [({}, scenario)]
    base = {k: v for k, v in scenario.raw.items() if k != "sweep"}
    axes = [key for key, _ in scenario.sweep]
    runs = []
    for i, combo in enumerate(itertools.product(*(values for _, values in scenario.sweep))):
        source = f"{scenario.source} [sweep run {i}]"
        raw = base
        # bundles first (one may replace a whole component table), then the plain keys
        for value in combo:
            for dotted, v in (value.items() if isinstance(value, dict) else ()):
                if dotted != "label":
                    raw = apply(raw, dotted, v, source)
        for key, value in zip(axes, combo):
            if not isinstance(value, dict):
                raw = apply(raw, key, value, source)
        raw = apply(raw, "name", f"{scenario.name}-{i:03d}", source)
        values = {key: value["label"] if isinstance(value, dict) else value for key, value in zip(axes, combo)}
        runs.append((values, validate(raw, source)))
    return runs
