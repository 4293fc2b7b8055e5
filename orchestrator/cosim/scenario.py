"""Scenario files: TOML in, a validated frozen :class:`Scenario` out.

Schema (every key is checked; unknown keys are errors)::

    name = "paper_c1"              # required; also the name of the CSV
    stop_time = 20.0               # required: the end time [s] as in FMI, > start_time
    start_time = 0.0               # optional [s]
    fmi_version = 2                # optional: 2 (build/fmus) or 3 (build/fmus/fmi3, pythonfmu3)
    output_interval = 0.001        # optional [s], a multiple of plant.step (default: plant.step)
                                   # stop_time - start_time must be a whole number of plant steps; when
                                   # it is not one of controller steps, the last controller step is shorter
    description = "..."            # optional

    [plant]                        # and [controller], both required
    fmu = "FlexJointPlant"         # a model of `flexcosim build`, or a path to a .fmu file
                                   # (relative to the scenario file)
    step = 0.001                   # communication step [s], > 0
    [plant.parameters]             # optional: FMU parameter values, checked against the FMU
    i_max1 = 1.2                   # a TOML inf or nan is passed on to the parameter checks

    [master]                       # optional
    algorithm = "gauss-seidel"     # or "jacobi"
    delay_steps = 0                # integer >= 0, in controller samples
    divergence_limit = 100.0       # |q| beyond this [rad] stops the run as diverged
    state_limit = 100.0            # a controller state (in rad) beyond this stops the run as a runaway
    max_result_bytes = 4294967296  # a run whose table (rows x columns x 8 bytes) would exceed this
                                   # is refused before it starts (default 4 GiB)

    [[connections]]                # optional; default: connect outputs to inputs by name
    from = "plant.q_l1"
    to = "controller.q_l1"

    [sweep]                        # optional: lists over dotted keys, run as their product
    "controller.step" = [0.001, 0.01]
    "controller.parameters.observer_method" = ["euler", "rk4"]

Errors are collected, not raised one by one: :class:`ScenarioError` lists
every problem, each naming the file and the key.
"""
import copy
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

from fmus.faults import is_number

from ..errors import FlexcosimError

ALGORITHMS = ("gauss-seidel", "jacobi")
MAX_RESULT_BYTES = 4 * 2**30
_MAX_STEPS = 2**53  # beyond this a float step index no longer counts exactly
_ROLES = ("plant", "controller")
_BARE_WORD = re.compile(r"^[A-Za-z_./~][A-Za-z0-9_./+~-]*$")


class ScenarioError(FlexcosimError):
    """One or more problems in a scenario; ``problems`` lists them."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("\n  ".join(["invalid scenario:"] + self.problems))

    def __reduce__(self):  # so that it survives the trip back from a sweep worker
        return type(self), (self.problems,)


@dataclasses.dataclass(frozen=True)
class Component:
    """One FMU of the system: which FMU, its communication step and its parameters."""

    fmu: str
    step: float
    parameters: dict


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``source`` is the file it came from (for messages and paths)."""

    name: str
    stop_time: float
    plant: Component
    controller: Component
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
    sweep: tuple = ()  # ((dotted key, (values...)), ...)
    source: str = "<scenario>"
    raw: Any = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def ratio(self):
        """N = controller.step / plant.step (validated to be an integer)."""
        return int(round(self.controller.step / self.plant.step))

    @property
    def plant_steps(self):
        """Number of plant steps from start_time to stop_time (validated to be whole)."""
        return int(round((self.stop_time - self.start_time) / self.plant.step))

    def fmu_path(self, role, fmu_dir):
        """The .fmu file of ``role``: a path (relative to the scenario file) or a built model."""
        value = getattr(self, role).fmu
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


class _Checker:
    """Collects problems while reading a raw scenario dict."""

    def __init__(self, source):
        self.source = source
        self.problems = []

    def problem(self, key, message):
        self.problems.append(f"{self.source}: {key}: {message}")

    def table(self, data, key, allowed, required=()):
        if not isinstance(data, dict):
            self.problem(key, f"must be a table, got {type(data).__name__}")
            return {}
        for name in data:
            if name not in allowed:
                close = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else f" (allowed: {', '.join(allowed)})"
                self.problem(f"{key}.{name}" if key else name, f"unknown key{hint}")
        for name in required:
            if name not in data:
                self.problem(f"{key}.{name}" if key else name, "is required")
        return data

    def number(self, data, key, dotted, positive=False, default=None):
        if key not in data:
            return default
        value = data[key]
        if not is_number(value) or not math.isfinite(value):
            self.problem(dotted, f"must be a finite number, got {value!r}")
            return default
        if positive and value <= 0:
            self.problem(dotted, f"must be > 0, got {value!r}")
            return default
        return float(value)

    def string(self, data, key, dotted, default=None):
        if key not in data:
            return default
        if not isinstance(data[key], str) or not data[key]:
            self.problem(dotted, f"must be a non-empty string, got {data[key]!r}")
            return default
        return data[key]


def _component(check, data, role):
    data = check.table(data, role, ("fmu", "step", "parameters"), required=("fmu", "step"))
    fmu = check.string(data, "fmu", f"{role}.fmu", default="")
    step = check.number(data, "step", f"{role}.step", positive=True)
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        check.problem(f"{role}.parameters", "must be a table")
        parameters = {}
    for name, value in parameters.items():
        # a non-finite float (TOML inf, nan) is left to the typed parameter checks: i_max = inf is valid
        if isinstance(value, (dict, list)):
            check.problem(f"{role}.parameters.{name}", f"must be a number, string or boolean, got {value!r}")
    return Component(fmu=fmu, step=step, parameters=dict(parameters))


def _connections(check, data):
    if not isinstance(data, list):
        check.problem("connections", "must be an array of tables [[connections]]")
        return ()
    out = []
    for i, item in enumerate(data):
        key = f"connections[{i}]"
        item = check.table(item, key, ("from", "to"), required=("from", "to"))
        ends = []
        for end in ("from", "to"):
            value = item.get(end, "")
            if not (isinstance(value, str) and value.partition(".")[0] in _ROLES and value.partition(".")[2]):
                check.problem(f"{key}.{end}", f"must be 'plant.<variable>' or 'controller.<variable>', got {value!r}")
            ends.append(value)
        out.append(tuple(ends))
    return tuple(out)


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
        out.append((key, tuple(values)))
    return tuple(out)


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
    check = _Checker(source)
    top = ("name", "description", "stop_time", "start_time", "output_interval", "fmi_version", "plant",
           "controller", "master", "connections", "sweep")
    raw = check.table(raw, "", top, required=("name", "stop_time", "plant", "controller"))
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
    plant = _component(check, raw.get("plant", {}), "plant")
    controller = _component(check, raw.get("controller", {}), "controller")
    master = check.table(raw.get("master", {}), "master",
                         ("algorithm", "delay_steps", "divergence_limit", "state_limit", "max_result_bytes"))
    algorithm = check.string(master, "algorithm", "master.algorithm", default="gauss-seidel")
    if algorithm not in ALGORITHMS:
        check.problem("master.algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    delay = master.get("delay_steps", 0)
    if not (isinstance(delay, int) and not isinstance(delay, bool) and delay >= 0):
        check.problem("master.delay_steps", f"must be an integer >= 0, got {delay!r}")
        delay = 0
    limit = check.number(master, "divergence_limit", "master.divergence_limit", positive=True, default=100.0)
    state_limit = check.number(master, "state_limit", "master.state_limit", positive=True, default=100.0)
    max_bytes = check.number(master, "max_result_bytes", "master.max_result_bytes", positive=True,
                             default=MAX_RESULT_BYTES)
    output_interval = check.number(raw, "output_interval", "output_interval", positive=True)
    if plant.step and controller.step:
        ratio = controller.step / plant.step
        if not _whole(ratio):
            check.problem("controller.step", f"must be an integer multiple N >= 1 of plant.step = {plant.step:g} s "
                                             f"(got ratio {ratio:.9g})")
        if output_interval is not None and not _whole(output_interval / plant.step):
            check.problem("output_interval", f"must be an integer multiple of plant.step = {plant.step:g} s")
        steps = None if stop_time is None else (stop_time - start_time) / plant.step
        if steps is not None and steps > _MAX_STEPS:
            check.problem("stop_time", f"from start_time = {start_time:g} s to {stop_time:g} s is {steps:.3g} "
                                       f"plant steps of {plant.step:g} s, more than the 2**53 that can be counted")
        elif steps is not None and not _whole(steps):
            check.problem("stop_time", f"must be a whole number of plant steps ({plant.step:g} s) after "
                                       f"start_time = {start_time:g} s, got {stop_time:g} s")
    fmi_version = raw.get("fmi_version", 2)
    if fmi_version not in (2, 3) or isinstance(fmi_version, bool):
        check.problem("fmi_version", f"must be 2 or 3, got {fmi_version!r}")
    connections = _connections(check, raw.get("connections", []))
    sweep = _sweep(check, raw.get("sweep", {}))
    if check.problems:
        raise ScenarioError(check.problems)
    return Scenario(name=name, stop_time=stop_time, start_time=start_time, plant=plant, controller=controller,
                    algorithm=algorithm, delay_steps=delay, divergence_limit=limit, state_limit=state_limit,
                    max_result_bytes=max_bytes,
                    output_interval=output_interval, description=raw.get("description", ""), fmi_version=fmi_version,
                    connections=connections, sweep=sweep, source=str(source), raw=raw)


def parse_assignment(text):
    """``KEY=VALUE`` of ``--set``: VALUE is TOML, and a bare word is a string.

    Parameters
    ----------
    text : str
        One ``--set`` argument, e.g. ``"controller.step=0.016"`` or
        ``"controller.parameters.observer_method=rk4"``.

    Returns
    -------
    key : str
        The dotted key, stripped of surrounding whitespace.
    value : object
        The TOML value (int, float, bool, str, list, ...), or the bare word
        itself as a str when VALUE is not valid TOML.

    Raises
    ------
    ScenarioError
        ``text`` has no ``=``, an empty VALUE or a KEY that is not dotted
        identifiers; or VALUE is neither a TOML value nor a bare word.
    """
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*", key) or not value:
        raise ScenarioError([f"--set {text!r}: expected KEY=VALUE with a dotted KEY, e.g. controller.step=0.016"])
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.fullmatch(value):
            return key, value
        raise ScenarioError([f"--set {text!r}: {value!r} is neither a TOML value nor a bare word"]) from None


def apply(raw, key, value, source="<scenario>"):
    """A copy of ``raw`` with the dotted ``key`` set to ``value`` (tables created as needed).

    ``source`` names the scenario (file, sweep run) in the error for a key whose parent is not a table.

    Parameters
    ----------
    raw : dict
        A raw scenario dict; it is deep-copied, not changed.
    key : str
        A dotted key, e.g. ``"plant.parameters.i_max1"``.
    value : object
        The value to set; it is not validated here (see :func:`validate`).
    source : str or path-like
        The scenario's name in the error message.

    Returns
    -------
    dict
        The modified copy of ``raw``.

    Raises
    ------
    ScenarioError
        A part of ``key`` before the last one names a value that is not a table.
    """
    raw = copy.deepcopy(raw)
    node = raw
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ScenarioError([f"{source}: {key}: {'.'.join(parts[:i + 1])} is not a table"])
        node = child
    node[parts[-1]] = value
    return raw


def load(path, overrides=()):
    """Read, override (``--set`` strings) and validate a scenario file.

    Parameters
    ----------
    path : path-like
        The scenario TOML file.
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
        The file is missing, unreadable or not valid TOML; an override is
        malformed, sets a key below a non-table or sets a key that the
        ``[sweep]`` sets in every run; or the overridden scenario is invalid
        (every problem listed).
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
    keys = []
    for text in overrides:
        key, value = parse_assignment(text)
        raw = apply(raw, key, value, source=path)
        keys.append(key)
    scenario = validate(raw, path)
    swept = [key for key in keys if key in dict(scenario.sweep)]
    if swept:  # the sweep would set them again in every run: the override would do nothing
        raise ScenarioError([f"{path}: --set {key}: this key is swept ([sweep] sets it in every run); change "
                             f"its values in the scenario's [sweep] table instead" for key in swept])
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
    keys = [k for k, _ in scenario.sweep]
    base = {k: v for k, v in scenario.raw.items() if k != "sweep"}
    runs = []
    for i, combo in enumerate(itertools.product(*(values for _, values in scenario.sweep))):
        source = f"{scenario.source} [sweep run {i}]"
        raw = base
        for key, value in zip(keys, combo):
            raw = apply(raw, key, value, source)
        raw = apply(raw, "name", f"{scenario.name}-{i:03d}", source)
        runs.append((dict(zip(keys, combo)), validate(raw, source)))
    return runs
