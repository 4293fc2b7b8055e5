"""Which equation modules stand behind each FMU model name."""
from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.plant import flexjoint

PLANT = "FlexJointPlant"

#: controller FMU model name -> its law module
LAWS = {"PiPbc": pi_pbc, "SatPbc": sat_pbc, "SatIntPbc": sat_int_pbc}

__all__ = ["PLANT", "LAWS", "flexjoint"]
