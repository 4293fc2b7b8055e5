"""``--set`` overrides: ``KEY=VALUE`` parsed, a dotted key set in a raw scenario, a problem blamed on its ``--set``."""
import copy
import re

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ..errors import ScenarioError

_BARE_WORD = re.compile(r"^[A-Za-z_./~][A-Za-z0-9_./+~-]*$")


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

    Under ``sweep`` and ``montecarlo`` the rest of the key is one key of that table, itself
    dotted: ``montecarlo.plant.parameters.D_m1`` sets ``"plant.parameters.D_m1"`` of ``[montecarlo]``.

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
    return apply_all(copy.deepcopy(raw), [(key, value)], source)


def _parts(key):
    """The tables of a dotted key, then its name: under ``sweep`` and ``montecarlo`` the rest is one key."""
    parts = key.split(".")
    if parts[0] in ("sweep", "montecarlo") and len(parts) > 2:  # their keys are dotted keys themselves
        parts = [parts[0], ".".join(parts[1:])]
    return parts


def apply_all(raw, items, source="<scenario>"):
    """A copy of ``raw`` with each dotted key of ``items`` set in turn, as :func:`apply` would.

    Only the tables on the keys' paths are copied: the rest is shared with ``raw``, so the result
    is for reading (:func:`orchestrator.cosim.scenario.validate`); :func:`apply` it to change it
    again. A Monte Carlo study makes one scenario per sample this way, without a deep copy each.

    Parameters
    ----------
    raw : dict
        A raw scenario dict; not changed.
    items : iterable of tuple
        ``(dotted key, value)`` pairs.
    source : str or path-like
        The scenario's name in the error message.

    Returns
    -------
    dict

    Raises
    ------
    ScenarioError
        A part of a key before its last one names a value that is not a table.
    """
    out = dict(raw)
    fresh = {id(out)}  # the tables made or copied here, which may be changed
    for key, value in items:
        parts, node = _parts(key), out
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None or isinstance(child, dict) and id(child) not in fresh:
                child = node[part] = {} if child is None else dict(child)
                fresh.add(id(child))
            elif not isinstance(child, dict):
                raise ScenarioError([f"{source}: {key}: {'.'.join(parts[:i + 1])} is not a table"])
            node = child
        node[parts[-1]] = value
    return out


def blame_overrides(error, source, overrides):
    """``error`` again, each problem with a key that a ``--set`` gave naming that ``--set``.

    ``"paper_c1.toml: stop_tim: unknown key"`` becomes ``"paper_c1.toml (--set
    stop_tim=2): stop_tim: unknown key"``: the key is not in the file.

    Parameters
    ----------
    error : ScenarioError
    source : path-like
        The scenario file the problems name.
    overrides : iterable of str
        The ``KEY=VALUE`` strings of ``--set``.

    Returns
    -------
    ScenarioError
    """
    given = []
    for text in overrides:
        try:
            given.append((parse_assignment(text)[0], text))
        except ScenarioError:
            continue
    head = f"{source}: "

    def blamed(problem):
        for key, text in reversed(given):  # the last --set of a key is the one that counts
            rest = problem[len(head):]
            if problem.startswith(head) and rest.startswith(key) and rest[len(key):len(key) + 1] in (":", ".", "["):
                return f"{source} (--set {text}): {rest}"
        return problem

    return ScenarioError([blamed(problem) for problem in error.problems])
