"""Studies of many runs: sweeps, Monte Carlo, the step study, the paper's experiments and its claims."""
