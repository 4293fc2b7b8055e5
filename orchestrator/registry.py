"""Which equation modules stand behind each FMU model name."""
from fmus.controller import pi_pbc, sat_int_pbc, sat_pbc
from fmus.plant import flexjoint

PLANT = "FlexJointPlant"

#: controller FMU model name -> its law module
LAWS = {"PiPbc": pi_pbc, "SatPbc": sat_pbc, "SatIntPbc": sat_int_pbc}



def controller_law(scenario):
    """``(law module, its Parameters)`` for a scenario's flexcosim controller; ``(None, None)`` for a foreign FMU."""
    law = LAWS.get(scenario.controller.fmu)
    if law is None:
        return None, None
    fields = law.Parameters.__dataclass_fields__
    return law, law.Parameters(**{k: float(v) for k, v in scenario.controller.parameters.items() if k in fields})


__all__ = ["PLANT", "LAWS", "flexjoint", "controller_law"]
