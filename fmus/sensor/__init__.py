"""Sensors between the plant and a controller: equations and FMU glue (the incremental encoders)."""
