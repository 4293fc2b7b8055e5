"""What people look at: the figures of runs and studies, ``flexcosim plot``, and the paper's report.md."""
