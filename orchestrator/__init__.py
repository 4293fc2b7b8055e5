"""flexcosim: the paper's flexible-joint robot and its PBCs as FMI co-simulation components."""
__version__ = "0.1.0"
