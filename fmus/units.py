"""The SI base-unit exponents of every unit the FMUs declare (stdlib only).

The model descriptions write each unit with its ``BaseUnit`` from :data:`BASE_UNITS`, so that a
tool can check and convert units; a unit that the table lacks is refused (:func:`unit_definitions`
raises), so an FMU never declares a unit it does not define. FMI 2.0 and 3.0 share the element.
"""
from xml.etree.ElementTree import Element, SubElement

#: Unit name -> its exponents of the SI base units (and rad), as ``BaseUnit`` writes them; factor 1,
#: offset 0. ``"1"`` has none: it is dimensionless. The names follow Modelica's unit syntax.
BASE_UNITS = {
    "1": {},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "rad": {"rad": 1},
    "1/rad": {"rad": -1},
    "rad/s": {"rad": 1, "s": -1},
    "A": {"A": 1},
    "A/rad": {"A": 1, "rad": -1},
    "A.s/rad": {"A": 1, "s": 1, "rad": -1},
    "rad/(A.s)": {"rad": 1, "A": -1, "s": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}
#: The order of the exponents in ``BaseUnit`` (the standards' attribute order).
_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class UnknownUnitError(ValueError):
    """A variable declares a unit that :data:`BASE_UNITS` does not define."""


def base_unit(name):
    """The ``BaseUnit`` attributes of unit ``name``: its nonzero exponents, as strings.

    Raises
    ------
    UnknownUnitError
        ``name`` is not in :data:`BASE_UNITS`.
    """
    try:
        exponents = BASE_UNITS[name]
    except KeyError:
        raise UnknownUnitError(f"unit {name!r} has no SI exponents in fmus/units.py BASE_UNITS: add it there")\
            from None
    return {k: str(exponents[k]) for k in _ORDER if exponents.get(k)}


def unit_definitions(units):
    """A ``UnitDefinitions`` element with each of ``units`` and its ``BaseUnit``.

    A dimensionless unit ("1") gets a ``BaseUnit`` without exponents: that declares it dimensionless.
    """
    definitions = Element("UnitDefinitions")
    for name in units:
        SubElement(SubElement(definitions, "Unit", attrib={"name": name}), "BaseUnit", attrib=base_unit(name))
    return definitions
