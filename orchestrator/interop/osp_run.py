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

    Returns a DataFrame with ``time`` and ``<simulator>.<variable>`` columns, one row per base step.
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
