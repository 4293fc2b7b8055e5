"""FMU glue of the PI-PBC of Prop. 1."""
from ..fmi_glue import ControllerSlave
from . import pi_pbc


class PiPbc(ControllerSlave):
    description = "PI-PBC of Prop. 1 (needs velocities), Wesselink, Borja, Scherpen"
    law = pi_pbc
