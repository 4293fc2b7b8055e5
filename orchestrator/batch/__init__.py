"""The batch engine: many runs of flexcosim's own models at once, on the FMUs' own equations, compiled."""
