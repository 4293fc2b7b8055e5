"""The flexible-joint robot of the paper: equations and FMU glue."""
