"""FMU glue of the saturated position-only PBC of Prop. 2."""
from ..fmi_glue import ControllerSlave
from . import sat_pbc


class SatPbc(ControllerSlave):
    description = "Saturated position-only PBC of Prop. 2, Wesselink, Borja, Scherpen"
    law = sat_pbc
