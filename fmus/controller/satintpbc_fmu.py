"""FMU glue of the saturated PBC with integral-like action of Prop. 3."""
from ..fmi_glue import ControllerSlave
from . import sat_int_pbc


class SatIntPbc(ControllerSlave):
    description = "Saturated position-only PBC with integral-like state of Prop. 3, Wesselink, Borja, Scherpen"
    law = sat_int_pbc
