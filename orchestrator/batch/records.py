"""Each run's parameters as the compiled loop takes them: records with the fields of the models' dataclasses.

The equations read their parameters as attributes (``P.a1``, ``P.q_ref``);
the compiled loop gives them a record (a namedtuple) of the same names and
values: every field of the dataclass, and the attributes it derives in
``__post_init__`` (the pairs ``q_ref = (q_ref1, q_ref2)``, the encoder's
per-channel tuples). The three controller laws share one record type, the
union of their fields and of the observer options, so that one compiled loop
runs every law (a field a law does not have holds its default, never read).
"""
import collections
import dataclasses

from fmus.controller import interface, pi_pbc, sat_int_pbc, sat_pbc
from fmus.numerics import Tolerances
from fmus.plant import flexjoint
from fmus.sensor import encoder

#: The controller laws the batch runs, in the order of their code in the compiled loop.
LAWS = {"SatPbc": sat_pbc, "SatIntPbc": sat_int_pbc, "PiPbc": pi_pbc}


def _attributes(instance):
    """The attributes the equations read: the fields, then what ``__post_init__`` derived, in that order."""
    names = [f.name for f in dataclasses.fields(instance)]
    return names + [name for name in vars(instance) if name not in names]


def _record_type(name, defaults):
    """A namedtuple of every attribute of the default instances, and a record of those defaults."""
    fields = {}
    for instance in defaults:
        fields.update((a, getattr(instance, a)) for a in _attributes(instance) if a not in fields)
    return collections.namedtuple(name, fields), fields


def _typed(value):
    """A value as the compiled loop holds it: a float, a tuple of floats, or a string."""
    if isinstance(value, str):
        return value
    if isinstance(value, tuple):
        return tuple(float(v) for v in value)
    return float(value)


PlantRecord, _PLANT = _record_type("PlantRecord", [flexjoint.PlantParameters()])
ToleranceRecord, _TOLERANCES = _record_type("ToleranceRecord", [Tolerances()])
LawRecord, _LAW = _record_type("LawRecord", [law.Parameters() for law in LAWS.values()]
                               + [interface.ObserverOptions()])
EncoderRecord, _ENCODER = _record_type("EncoderRecord", [encoder.EncoderParameters()])


def record(kind, *instances):
    """The record of one run's parameter instances (the dataclasses of a component).

    Parameters
    ----------
    kind : type
        :data:`PlantRecord`, :data:`ToleranceRecord`, :data:`LawRecord` or :data:`EncoderRecord`.
    *instances : object
        Its parameter dataclasses; a field none of them has keeps the default.

    Returns
    -------
    namedtuple
    """
    defaults = {PlantRecord: _PLANT, ToleranceRecord: _TOLERANCES, LawRecord: _LAW, EncoderRecord: _ENCODER}[kind]
    values = dict(defaults)
    for instance in instances:
        values.update((a, getattr(instance, a)) for a in _attributes(instance))
    return kind(*(_typed(values[name]) for name in kind._fields))
