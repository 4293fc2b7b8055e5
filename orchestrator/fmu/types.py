"""The FMI variable types: what each is called in both FMI versions, its values, its table column, its conversions.

Every variable has a *kind*, the FMI 3.0 name of its type, which the FMI 2.0 types map onto:
Real is Float64, Integer Int32, Boolean Boolean, String String, and an FMI 2.0
Enumeration is read as an Integer (Int32), an FMI 3.0 one as an Int64. A kind says which
function reads and writes the variable (``fmi2GetInteger``, ``fmi3GetUInt16``...), which
Python values it takes, and the dtype of its column in a result table. Clocks are no
kind: the master does not run clocked FMUs.

Connections join variables of one kind. :data:`CONVERSIONS` are those a scenario may ask for
(``convert = true`` on a connection), each exact: an integer or a Boolean to a float of
either width, a Boolean to an integer, a Float32 to a Float64.
"""
import dataclasses

from .description import FmuError


@dataclasses.dataclass(frozen=True)
class Kind:
    """One FMI variable type.

    Attributes
    ----------
    name : str
        Its FMI 3.0 name, e.g. ``"Float64"``, ``"UInt8"``, ``"Binary"``.
    fmi2 : str or None
        The suffix of its FMI 2.0 functions (``fmi2GetReal``...), None where FMI 2.0 has no such type.
    dtype : str
        The numpy dtype of its column in a result table.
    bits : int
        The width of an integer kind (0 for the others).
    signed : bool
        Whether an integer kind is signed.
    """

    name: str
    fmi2: str | None
    dtype: str
    bits: int = 0
    signed: bool = True

    @property
    def is_float(self):
        return self.name.startswith("Float")

    @property
    def is_integer(self):
        return self.bits > 0

    def function(self, fmi3, get):
        """The name of the FMI function that reads (``get``) or writes a variable of this kind."""
        return f"fmi{3 if fmi3 else 2}{'Get' if get else 'Set'}{self.name if fmi3 else self.fmi2}"

    def fits(self, value):
        """Whether a Python value (from a scenario) can be given to a variable of this kind."""
        if self.is_float:
            return isinstance(value, (int, float)) and not isinstance(value, bool)
        if self.is_integer:
            low = -(1 << (self.bits - 1)) if self.signed else 0
            high = (1 << (self.bits - (1 if self.signed else 0))) - 1
            return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high
        if self.name == "Binary":
            return isinstance(value, bytes) or isinstance(value, str) and _is_hex(value)
        return isinstance(value, {"Boolean": bool, "String": str}[self.name])

    def python(self, value):
        """``value`` (one that :meth:`fits`) as this kind's Python type: float, int, bool, str or bytes.

        A Binary value given as a string (as TOML can give it) is its bytes in hexadecimal digits.
        """
        if self.is_float:
            return float(value)
        return bytes.fromhex(value) if self.name == "Binary" and isinstance(value, str) else value

    def parse(self, text):
        """A start value as a model description writes it, as a Python value; None for None."""
        if text is None:
            return None
        if self.is_float:
            return float(text)
        if self.is_integer:
            return int(text)
        if self.name == "Boolean":
            return text.strip().lower() in ("true", "1")
        return bytes.fromhex(text) if self.name == "Binary" else text


def _is_hex(text):
    try:
        bytes.fromhex(text)
    except ValueError:
        return False
    return True


def _integers():
    out = {}
    for bits in (8, 16, 32, 64):
        for signed in (True, False):
            name = f"{'' if signed else 'U'}Int{bits}"
            out[name] = Kind(name, "Integer" if name == "Int32" else None, name.lower(), bits, signed)
    return out


#: Every kind by its FMI 3.0 name.
KINDS = {"Float64": Kind("Float64", "Real", "float64"), "Float32": Kind("Float32", None, "float32"), **_integers(),
         "Boolean": Kind("Boolean", "Boolean", "bool"), "String": Kind("String", "String", "object"),
         "Binary": Kind("Binary", None, "object")}
FLOAT64 = KINDS["Float64"]
_FMI2 = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Int32", "Boolean": "Boolean", "String": "String"}

#: (source kind, target kind) pairs that ``convert = true`` allows, each exact for every value.
CONVERSIONS = frozenset(
    [(i, f) for i in KINDS if KINDS[i].is_integer for f in ("Float64", "Float32")
     if KINDS[i].bits < (54 if f == "Float64" else 25)]
    + [("Boolean", f) for f in ("Float64", "Float32")] + [("Boolean", i) for i in KINDS if KINDS[i].is_integer]
    + [("Float32", "Float64")])

#: :data:`CONVERSIONS` in words, for messages and documentation.
CONVERSIONS_TEXT = ("an integer of up to 32 bits (FMI 2.0: Integer) or a Boolean to Float64 (FMI 2.0: Real), one of "
                    "up to 16 bits or a Boolean to Float32, a Boolean to an integer (0 or 1), Float32 to Float64")


def kind_of(variable, fmi3):
    """The kind of a model variable.

    Parameters
    ----------
    variable : fmpy.model_description.ModelVariable
    fmi3 : bool
        Whether its FMU is an FMI 3.0 one.

    Returns
    -------
    Kind

    Raises
    ------
    FmuError
        A type the master does not run (a Clock), or one it does not know.
    """
    name = variable.type if fmi3 else _FMI2.get(variable.type)
    if fmi3 and name == "Enumeration":
        name = "Int64"
    if name not in KINDS:
        raise FmuError(f"{variable.name} is a {variable.type}, which the master does not support")
    return KINDS[name]


def converter(source, target):
    """The function that converts a value of kind ``source`` to kind ``target``, or None if none is offered.

    Parameters
    ----------
    source, target : Kind

    Returns
    -------
    callable or None
        ``float`` or ``int`` for a pair in :data:`CONVERSIONS`; None for others.
    """
    if (source.name, target.name) not in CONVERSIONS:
        return None
    return int if target.is_integer else float
