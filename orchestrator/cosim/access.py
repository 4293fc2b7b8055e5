"""The native FMI get and set calls of one variable kind, over ctypes buffers made once.

:class:`~orchestrator.cosim.instance.FmuInstance` reads and writes Float64 variables (FMI 2.0
Real) by its own code, the master's hot path; every other kind goes through a call made here:
``call() -> status`` over buffers allocated once, with the values converted between their C
form and Python's (int, bool, str, bytes).
"""
import ctypes

#: The C element type of each kind, per FMI version (FMI 2.0: Boolean is an int, Integer 32 bits).
_C_TYPES = {
    2: {"Float64": ctypes.c_double, "Int32": ctypes.c_int, "Boolean": ctypes.c_int, "String": ctypes.c_char_p},
    3: {"Float64": ctypes.c_double, "Float32": ctypes.c_float, "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8,
        "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
        "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Boolean": ctypes.c_bool, "String": ctypes.c_char_p},
}
_BINARY = ctypes.POINTER(ctypes.c_uint8)


def _from_c(kind, fmi3):
    """What turns one C value of the buffer into its Python value; None where ctypes gives it already."""
    if kind.name == "String":
        return lambda v: v.decode("utf-8", errors="replace") if v is not None else ""
    if kind.name == "Boolean" and not fmi3:
        return bool
    return None


def _to_c(kind):
    """What turns one Python value into the buffer's; None where ctypes takes it as it is."""
    if kind.name == "String":
        return lambda v: v.encode("utf-8")
    if kind.name == "Boolean":
        return bool
    return None


def getter(function, component, refs, kind, fmi3):
    """A call that reads variables of one kind.

    Parameters
    ----------
    function : callable
        The FMI function (``fmi2GetInteger``, ``fmi3GetBinary``...), called with ctypes arguments;
        it returns the FMI status.
    component : ctypes.c_void_p
        The instance.
    refs : list of int
        The variables' value references.
    kind : Kind
        Their kind (:mod:`orchestrator.fmu.types`).
    fmi3 : bool
        Whether the FMU is an FMI 3.0 one (its functions take the number of values too).

    Returns
    -------
    callable
        ``() -> (status, values)``: the FMI status and the values as Python objects, in ``refs``' order.
    """
    n = len(refs)
    vr = (ctypes.c_uint * n)(*refs)
    if kind.name == "Binary":
        sizes, values = (ctypes.c_size_t * n)(), (_BINARY * n)()

        def get_binary():
            status = function(component, vr, n, sizes, values, n)
            return status, [ctypes.string_at(values[k], sizes[k]) if values[k] else b"" for k in range(n)]

        return get_binary
    values = (_C_TYPES[3 if fmi3 else 2][kind.name] * n)()
    args = (component, vr, n, values) + ((n,) if fmi3 else ())
    convert = _from_c(kind, fmi3)

    def get():
        status = function(*args)
        return status, list(values) if convert is None else [convert(v) for v in values]

    return get


def setter(function, component, refs, kind, fmi3):
    """A call that writes variables of one kind.

    Parameters
    ----------
    function : callable
        The FMI function (``fmi2SetInteger``, ``fmi3SetBinary``...); it returns the FMI status.
    component : ctypes.c_void_p
        The instance.
    refs : list of int
        The variables' value references.
    kind : Kind
        Their kind.
    fmi3 : bool
        Whether the FMU is an FMI 3.0 one.

    Returns
    -------
    callable
        ``(values) -> status``: writes the Python values, in ``refs``' order, and gives the FMI status.
    """
    n = len(refs)
    vr = (ctypes.c_uint * n)(*refs)
    if kind.name == "Binary":
        sizes, pointers = (ctypes.c_size_t * n)(), (_BINARY * n)()

        def set_binary(given):
            buffers = [(ctypes.c_uint8 * len(b)).from_buffer_copy(b) for b in given]  # alive during the call
            for k, buffer in enumerate(buffers):
                sizes[k], pointers[k] = len(buffer), ctypes.cast(buffer, _BINARY)
            return function(component, vr, n, sizes, pointers, n)

        return set_binary
    values = (_C_TYPES[3 if fmi3 else 2][kind.name] * n)()
    args = (component, vr, n, values) + ((n,) if fmi3 else ())
    convert = _to_c(kind)

    def set_values(given):
        values[:] = given if convert is None else [convert(v) for v in given]
        return function(*args)

    return set_values
