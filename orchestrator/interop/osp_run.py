"""Run an exported system in libcosim (libcosimpy) and tabulate it like flexcosim's results.

Any number of simulators: each steps at its own multiple of the base step,
and libcosim's observer sees a simulator's values when its own step ends.
It samples them after the step and before the values are transferred, so
at time t it shows the plant's ``tau`` of the command applied *up to* t; the
angles, the encoder's measurements and the controller outputs are those at
t, as in flexcosim's table.
"""
import pandas as pd

from ..errors import FlexcosimError


def _execution(path):
    """A libcosim execution of an OSP system structure or of an SSP archive (its steps from its annotations)."""
    from libcosimpy.CosimExecution import CosimExecution

    if str(path).endswith(".ssp"):
        return CosimExecution.from_ssp_file(str(path))
    return CosimExecution.from_osp_config_file(str(path))


def run(xml_path, stop_time, base_step, variables):
    """Simulate ``stop_time`` seconds; ``variables`` maps simulator name -> Real variable names.

    Values are read with a last-value observer before the first step and
    after each base step; in the first row, before any step, libcosim shows
    0 for the controller's commands (the plant's and the encoder's outputs
    are there already).

    Parameters
    ----------
    xml_path : path-like
        An ``OspSystemStructure.xml``, e.g. from
        :func:`orchestrator.interop.export.osp`, or an ``.ssp`` archive from
        :func:`orchestrator.interop.export.ssp` (libcosim reads its steps
        from the ``osp:`` annotations; an SSD without a step size crashed
        libcosimpy 0.0.6).
    stop_time : float
        Simulated duration [s]: ``round(stop_time / base_step)`` base steps.
    base_step : float
        The system's base step [s] (the smallest step in an export of
        :mod:`~orchestrator.interop.export`); libcosim steps by the file's
        value, this one sets the row count and the ``time`` column.
    variables : dict
        Simulator name (e.g. ``"plant"``, ``"encoder"``, ``"controller"``) ->
        list of the names of its Real variables to record; any number of
        simulators.

    Returns
    -------
    pandas.DataFrame
        ``time`` = k ``base_step`` [s] for k = 0 .. steps, and one
        ``<simulator>.<variable>`` column per recorded variable, in the order
        of ``variables``.

    Raises
    ------
    FlexcosimError
        libcosimpy is not installed.
    KeyError
        A simulator or variable name is not in the system.
    """
    try:
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError:
        raise FlexcosimError("libcosimpy is not installed: pip install libcosimpy") from None
    log_output_level(CosimLogLevel.WARNING)
    execution = _execution(xml_path)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    reads = []
    for simulator, names in variables.items():
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(index[simulator])}
        reads.append((index[simulator], [refs[n] for n in names]))
    steps = int(round(stop_time / base_step))
    rows = []
    for k in range(steps + 1):
        row = [k * base_step]
        for slave, refs in reads:
            row += observer.last_real_values(slave, refs)
        rows.append(row)
        if k < steps:
            execution.step()
    columns = ["time"] + [f"{s}.{n}" for s, names in variables.items() for n in names]
    return pd.DataFrame(rows, columns=columns)
