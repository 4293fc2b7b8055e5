"""Many runs: run specifications, the executor seam (local processes, Dask), the workers, and what tells a finished run from one to do."""
