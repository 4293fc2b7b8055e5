"""FMU glue of the saturated position-only PBC of Prop. 2."""
from . import sat_pbc
from .slave import ControllerSlave


class SatPbc(ControllerSlave):
    description = "Saturated position-only PBC of Prop. 2, Wesselink, Borja, Scherpen"
    law = sat_pbc
