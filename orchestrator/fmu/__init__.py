"""Building the FMUs: bundling the :mod:`fmus` sources, the C loader in front of the runtime's binary, and reading what an FMU file declares."""
