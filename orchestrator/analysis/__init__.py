"""The linear sampled-data analysis of a scenario's loop and the monolithic reference, from the FMUs' own equations."""
