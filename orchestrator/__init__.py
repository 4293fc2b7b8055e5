"""flexcosim: the paper's flexible-joint robot and its PBCs as FMI co-simulation components.

The Python API (see :mod:`orchestrator.api`)::

    import orchestrator as fc
    scenario = fc.load("scenarios/paper_c1.toml", {"stop_time": 2.0})
    results = fc.run(scenario)                 # results.table: a DataFrame, units in .attrs["units"]
    fc.analyze(scenario)["max_stable_step"]    # [s]
"""
from .api import analyze, load, montecarlo, override, run, sweep
from .version import __version__

__all__ = ["load", "override", "run", "sweep", "montecarlo", "analyze", "__version__"]
