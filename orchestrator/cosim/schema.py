"""The parts of a scenario's system: components, their samplers, connections, what is recorded.

A component is a top-level table of the scenario with an ``fmu`` key; its
name is the table's name. A connection is a string or a table::

    connections = [
        "plant.q_l1 -> encoder.q_l1_true",            # one output to one input
        "encoder -> controller",                      # every input of controller from encoder's
                                                      #   output of the same name
        { from = "controller", to = "plant", delay_steps = 1 },
        { from = "counter.n", to = "plant.x", convert = true },  # Integer -> Real
    ]

Each reader here collects problems in a :class:`Checker`; nothing is raised
until the whole scenario has been read.
"""
import dataclasses
import difflib
import math
import re

from fmus.faults import is_number

NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_ARROW = re.compile(r"^\s*(\S+)\s*->\s*(\S+)\s*$")


class Checker:
    """Collects problems while reading a raw scenario dict, each naming the source and the key."""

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

    def fraction(self, data, key, dotted, upper, what):
        """A number in [0, upper), 0.0 when absent."""
        value = self.number(data, key, dotted, default=0.0)
        if value is not None and not 0.0 <= value < upper:
            self.problem(dotted, f"must be >= 0 and < {upper:g} ({what}), got {value!r}")
            return 0.0
        return value

    def integer(self, data, key, dotted, default=0):
        value = data.get(key, default)
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
            self.problem(dotted, f"must be an integer >= 0, got {value!r}")
            return default
        return value

    def string(self, data, key, dotted, default=None):
        if key not in data:
            return default
        if not isinstance(data[key], str) or not data[key]:
            self.problem(dotted, f"must be a non-empty string, got {data[key]!r}")
            return default
        return data[key]


@dataclasses.dataclass(frozen=True)
class Timing:
    """The sampler of a component, as a real digital controller has it (all zero: ideal).

    Attributes
    ----------
    computation_delay : float
        d in [0, 1): the outputs computed from the sample at s_k take effect at s_k + d h.
    jitter : float
        J in [0, 1 - d): the sample k is taken at s_k = t_k + e_k h, e_k uniform in [0, J).
    drop_probability : float
        p in [0, 1): the probability that sample k is dropped (its outputs are held).
    seed : int
        Seeds the generator of e_k and of the drops.
    """

    computation_delay: float = 0.0
    jitter: float = 0.0
    drop_probability: float = 0.0
    seed: int = 0

    @property
    def ideal(self):
        """True when the sampler is ideal: no delay, no jitter, no drops."""
        return not (self.computation_delay or self.jitter or self.drop_probability)


@dataclasses.dataclass(frozen=True)
class Component:
    """One FMU of the system: which FMU, its communication step, its parameters and its sampler."""

    fmu: str
    step: float
    parameters: dict
    timing: Timing = Timing()


@dataclasses.dataclass(frozen=True)
class Connection:
    """``source.output -> target.input``; a None variable connects every input of the target by name.

    ``delay_steps`` counts the source's communication steps; None takes ``master.delay_steps``
    for a connection from the component ``controller``, 0 otherwise. ``convert`` allows a
    conversion between the ends' types (:data:`orchestrator.fmu.types.CONVERSIONS`).
    """

    source: str
    output: str | None
    target: str
    input: str | None
    delay_steps: int | None = None
    convert: bool = False

    def __str__(self):
        return f"{self.source}{'.' + self.output if self.output else ''} -> {self.target}" \
               f"{'.' + self.input if self.input else ''}"


def _timing(check, data, key):
    data = check.table(data, key, [f.name for f in dataclasses.fields(Timing)])
    d = check.fraction(data, "computation_delay", f"{key}.computation_delay", 1.0, "a fraction of the step")
    jitter = check.fraction(data, "jitter", f"{key}.jitter", 1.0, "a fraction of the step")
    if d + jitter >= 1.0:  # the sum as the master forms it, so no rounding of 1 - d lets d + J = 1 through
        check.problem(f"{key}.jitter", f"must be >= 0 and < {1.0 - d:g} (a fraction of the step; with the "
                                       f"computation delay below 1, so that samples and their commands keep "
                                       f"their order), got {jitter!r}")
        jitter = 0.0
    p = check.fraction(data, "drop_probability", f"{key}.drop_probability", 1.0, "a probability")
    seed = check.integer(data, "seed", f"{key}.seed")
    return Timing(d, jitter, p, seed)


def component(check, data, name):
    """Read the component table ``name`` of a raw scenario into a :class:`Component`."""
    data = check.table(data, name, ("fmu", "step", "parameters", "timing"), required=("fmu", "step"))
    fmu = check.string(data, "fmu", f"{name}.fmu", default="")
    step = check.number(data, "step", f"{name}.step", positive=True)
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        check.problem(f"{name}.parameters", "must be a table")
        parameters = {}
    for key, value in parameters.items():
        # a non-finite float (TOML inf, nan) is left to the typed parameter checks: i_max = inf is valid
        if isinstance(value, (dict, list)):
            check.problem(f"{name}.parameters.{key}", f"must be a number, string or boolean, got {value!r}")
    timing = _timing(check, data["timing"], f"{name}.timing") if "timing" in data else Timing()
    return Component(fmu=fmu, step=step, parameters=dict(parameters), timing=timing)


def _end(check, value, key, components):
    """``"component.variable"`` or ``"component"`` -> (component, variable or None)."""
    name, dot, variable = value.partition(".") if isinstance(value, str) else ("", "", "")
    if not NAME.fullmatch(name) or (dot and not variable):
        check.problem(key, f"must be '<component>.<variable>' or '<component>', got {value!r}")
        return None
    if name not in components:
        close = difflib.get_close_matches(name, components, n=1, cutoff=0.6)
        hint = f"did you mean {close[0]!r}?" if close else f"the components are {', '.join(components)}"
        check.problem(key, f"no component {name!r} ({hint})")
        return None
    return name, variable or None


def connections(check, data, components):
    """Read the ``connections`` array into :class:`Connection` tuples (the endpoints' components checked)."""
    if not isinstance(data, list):
        check.problem("connections", "must be an array of strings 'a.x -> b.y' or of tables {from, to}")
        return ()
    out = []
    for i, item in enumerate(data):
        key = f"connections[{i}]"
        if isinstance(item, str):
            match = _ARROW.match(item)
            if not match:
                check.problem(key, f"must read '<component>[.<variable>] -> <component>[.<variable>]', got {item!r}")
                continue
            ends, delay, convert = match.groups(), None, False
        else:
            item = check.table(item, key, ("from", "to", "delay_steps", "convert"), required=("from", "to"))
            ends = item.get("from", ""), item.get("to", "")
            delay = check.integer(item, "delay_steps", f"{key}.delay_steps", default=None) \
                if "delay_steps" in item else None
            convert = item.get("convert", False)
            if not isinstance(convert, bool):
                check.problem(f"{key}.convert", f"must be true or false, got {convert!r}")
                convert = False
        source, target = (_end(check, end, key, components) for end in ends)
        if source is None or target is None:
            continue
        if (source[1] is None) != (target[1] is None):
            check.problem(key, f"connects a variable to a whole component ({item!r}): name a variable at both "
                               f"ends, or at neither (then inputs take the outputs of the same name)")
            continue
        if source[0] == target[0]:
            check.problem(key, f"connects {source[0]} to itself")
            continue
        out.append(Connection(source[0], source[1], target[0], target[1], delay, convert))
    return tuple(out)


def record(check, data, components):
    """Read ``record``: ``"component.variable"`` or ``"component"`` (all its outputs) strings."""
    if not isinstance(data, list) or not data:
        check.problem("record", "must be a non-empty array of '<component>.<variable>' or '<component>' strings")
        return None
    out = []
    for i, item in enumerate(data):
        end = _end(check, item, f"record[{i}]", components)
        if end is not None:
            out.append(end)
    return tuple(out)


#: Distribution name -> the names of its two parameters (all through scipy.stats; README, "Monte Carlo").
DISTRIBUTIONS = {"normal": ("mean", "std"), "uniform": ("lower", "upper"), "lognormal": ("mu", "sigma"),
                 "truncnormal": ("mean", "std")}
SAMPLING = ("random", "sobol", "lhs")
_MC_SETTINGS = ("sampling", "seed", "samples", "block")


@dataclasses.dataclass(frozen=True)
class Distribution:
    """The distribution of one sampled key.

    Attributes
    ----------
    kind : str
        ``normal`` (mean, std), ``uniform`` (lower, upper), ``lognormal`` (mu, sigma: those of
        the value's natural log) or ``truncnormal`` (mean, std of the normal before truncation).
    parameters : tuple of float
        Its two parameters, in that order.
    lower, upper : float
        The truncation bounds of ``truncnormal`` (-inf/inf where open); for the others, -inf and inf.
    """

    kind: str
    parameters: tuple
    lower: float = -math.inf
    upper: float = math.inf

    def describe(self):
        """As written in a scenario: ``{kind: [a, b]}`` and any bounds, for JSON."""
        out = {self.kind: list(self.parameters)}
        out.update((k, v) for k, v in (("lower", self.lower), ("upper", self.upper)) if math.isfinite(v))
        return out


@dataclasses.dataclass(frozen=True)
class MonteCarlo:
    """A scenario's ``[montecarlo]`` table.

    Attributes
    ----------
    distributions : tuple
        ``((dotted key, Distribution), ...)`` in the order of the file.
    sampling : str
        ``random``, ``sobol`` or ``lhs``.
    seed, samples : int or None
        Defaults for ``--seed`` and ``--samples``.
    block : int
        ``lhs``: the size of each Latin hypercube.
    """

    distributions: tuple
    sampling: str = "random"
    seed: int | None = None
    samples: int | None = None
    block: int = 64

    @property
    def keys(self):
        """The sampled dotted keys, in order."""
        return tuple(key for key, _ in self.distributions)


def _leaves(data, prefix, out):
    """Flatten nested tables to dotted keys; a table holding no table (``{ normal = [..] }``) is a leaf."""
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value and all(isinstance(v, dict) for v in value.values()):
            _leaves(value, f"{dotted}.", out)
        else:
            out.append((dotted, value))


def _distribution(check, key, value):
    where = f"montecarlo.{key}"
    example = "a table such as { normal = [mean, std] }"
    if not isinstance(value, dict):
        close = difflib.get_close_matches(key, _MC_SETTINGS, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        check.problem(where, f"unknown setting{hint}; a sampled key takes {example}, got {value!r}")
        return None
    kinds = [k for k in value if k in DISTRIBUTIONS]
    if len(kinds) != 1:
        check.problem(where, f"must name one distribution of {', '.join(DISTRIBUTIONS)}, e.g. "
                             f"{{ normal = [mean, std] }}, got {value!r}")
        return None
    kind = kinds[0]
    allowed = (kind, "lower", "upper") if kind == "truncnormal" else (kind,)
    for extra in set(value) - set(allowed):
        check.problem(f"{where}.{extra}", f"unknown key for {kind} (allowed: {', '.join(allowed)})")
    params = value[kind]
    names = DISTRIBUTIONS[kind]
    if not (isinstance(params, list) and len(params) == 2 and all(is_number(v) and math.isfinite(v) for v in params)):
        check.problem(f"{where}.{kind}", f"must be [{', '.join(names)}], two finite numbers, got {params!r}")
        return None
    a, b = map(float, params)
    if kind == "uniform" and not b > a:
        check.problem(f"{where}.{kind}", f"upper must be > lower, got [{a!r}, {b!r}]")
        return None
    if kind != "uniform" and not b > 0:
        check.problem(f"{where}.{kind}", f"{names[1]} must be > 0, got {b!r}")
        return None
    if kind != "truncnormal":
        return Distribution(kind, (a, b))
    bounds = [value.get(side) for side in ("lower", "upper")]
    for side, bound in zip(("lower", "upper"), bounds):
        if bound is not None and not (is_number(bound) and not math.isnan(bound)):
            check.problem(f"{where}.{side}", f"must be a number, got {bound!r}")
            return None
    if bounds == [None, None]:  # keep the sign of the mean
        if a == 0:
            check.problem(f"{where}.truncnormal", "a mean of 0 has no sign to keep: give lower and/or upper")
            return None
        bounds = [0.0, None] if a > 0 else [None, 0.0]
    lower = -math.inf if bounds[0] is None else float(bounds[0])
    upper = math.inf if bounds[1] is None else float(bounds[1])
    if not upper > lower:
        check.problem(where, f"upper must be > lower, got {lower!r} and {upper!r}")
        return None
    return Distribution(kind, (a, b), lower, upper)


def _existing(raw, key):
    """The value at a dotted key of a raw scenario, or None if there is none."""
    node = raw
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def montecarlo(check, data, raw):
    """Read the ``[montecarlo]`` table into a :class:`MonteCarlo` (problems collected in ``check``)."""
    if not isinstance(data, dict):
        check.problem("montecarlo", f"must be a table, got {type(data).__name__}")
        return None
    sampling = check.string(data, "sampling", "montecarlo.sampling", default="random")
    if sampling not in SAMPLING:
        check.problem("montecarlo.sampling", f"must be one of {', '.join(SAMPLING)}, got {sampling!r}")
    seed = check.integer(data, "seed", "montecarlo.seed", default=None) if "seed" in data else None
    samples = check.integer(data, "samples", "montecarlo.samples", default=None) if "samples" in data else None
    if samples == 0:
        check.problem("montecarlo.samples", "must be >= 1, got 0")
    block = check.integer(data, "block", "montecarlo.block", default=64)
    if block is not None and block < 1:
        check.problem("montecarlo.block", f"must be >= 1, got {block!r}")
    leaves = []
    _leaves({k: v for k, v in data.items() if k not in _MC_SETTINGS}, "", leaves)
    out = []
    for key, value in leaves:
        if key in [k for k, _ in out]:
            check.problem(f"montecarlo.{key}", "is given twice (once as a quoted dotted key, once as nested tables)")
            continue
        if key.split(".")[0] in ("name", "sweep", "montecarlo", "fmi_version"):
            check.problem(f"montecarlo.{key}", "cannot be sampled")
            continue
        current = _existing(raw, key)
        if current is not None and not (is_number(current) and not isinstance(current, bool)):
            check.problem(f"montecarlo.{key}", f"samples numbers, but {key} is {current!r} in the scenario")
            continue
        distribution = _distribution(check, key, value)
        if distribution is not None:
            out.append((key, distribution))
    if not leaves:
        check.problem("montecarlo", "samples nothing: give distributions, e.g. "
                                    "\"plant.parameters.D_m1\" = { normal = [8.435, 0.84] }")
    return MonteCarlo(tuple(out), sampling, seed, samples, block)
