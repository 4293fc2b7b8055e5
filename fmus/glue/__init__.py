"""FMI glue shared by the FMUs: variables with units, output groups, FMU state, errors.

The same glue serves FMI 2.0 (pythonfmu) and FMI 3.0 (pythonfmu3): the builder bundles
``fmi2_backend.py`` or ``fmi3_backend.py`` as ``fmi_backend``, which supplies the runtime's
classes and its way of writing units. :class:`fmus.glue.slave.GlueSlave`, the base of every FMU
class, is made of one mixin per job:

- :mod:`.declarations`: the variables, each declared once with its unit and description;
- :mod:`.outputs`: the output groups, each computed once per change of the state or the inputs;
- :mod:`.access`: the value getters and setters that the runtime calls, fast for outputs and inputs;
- :mod:`.state`: get/setFMUstate and their serialisation, of every attribute in ``state_attributes``;
- :mod:`.calls`: the other FMI calls, and the error policy: no exception leaves an FMI call;
- :mod:`.description`: what both FMI versions write alike into the model description.

:mod:`.sigint` defers a SIGINT that would be raised at the first instruction of an FMI call.
The modules import each other relatively, so that the build bundles them into each FMU; this
file imports nothing, so that a module of the package loads no more than it imports.
"""
