"""Other FMI tools: SSP and OSP export and import, runs in libcosim, FMI cross-check bundles."""
