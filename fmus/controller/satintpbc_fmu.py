"""FMU glue of the saturated PBC with integral-like action of Prop. 3."""
from . import sat_int_pbc
from .slave import ControllerSlave


class SatIntPbc(ControllerSlave):
    description = "Saturated position-only PBC with integral-like state of Prop. 3, Wesselink, Borja, Scherpen"
    law = sat_int_pbc
