"""Run an exported OSP system in libcosim (libcosimpy) and tabulate it like flexcosim's results.

libcosim's observer samples each simulator after its step and before the
values are transferred, so at time t it shows the plant's ``tau`` of the
command applied *up to* t; the angles and the controller outputs are those at
t, as in flexcosim's table.
"""
import pandas as pd

from ..errors import FlexcosimError


def run(xml_path, stop_time, base_step, variables):
    """Simulate ``stop_time`` seconds; ``variables`` maps simulator name -> Real variable names.

    Values are read with a last-value observer before the first step and
    after each base step; in the first row, before any step, libcosim shows
    0 for the controller's commands.

    Parameters
    ----------
    xml_path : path-like
        An ``OspSystemStructure.xml``, e.g. from
        :func:`orchestrator.interop.export.osp`.
    stop_time : float
        Simulated duration [s]: ``round(stop_time / base_step)`` base steps.
    base_step : float
        The system's ``BaseStepSize`` [s] (the plant's step in an export of
        :func:`~orchestrator.interop.export.osp`); libcosim steps by the
        XML's value, this one sets the row count and the ``time`` column.
    variables : dict
        Simulator name (``"plant"``, ``"controller"``) -> list of the names of
        its Real variables to record.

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
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError:
        raise FlexcosimError("libcosimpy is not installed: pip install libcosimpy") from None
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_osp_config_file(str(xml_path))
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
