"""Equations and FMI glue of the flexcosim FMUs (stdlib only).

Everything under this package is copied into the FMUs and runs inside any
Python-hosted FMI tool, so it imports nothing beyond the standard library and
the ``pythonfmu`` runtime bundled in each FMU (only the ``*_fmu`` modules and
:mod:`fmus.glue` import it). The equation modules are imported by the
orchestrator as well: the reference simulator and the linear analysis call the
very same functions as the FMUs.
"""
