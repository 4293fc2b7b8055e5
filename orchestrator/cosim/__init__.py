"""One co-simulation run: the scenario, its resolved parameters, the system of FMU instances, the master, the results and their metrics."""
