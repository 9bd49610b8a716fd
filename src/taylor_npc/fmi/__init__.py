"""FMI layer: what turns the core into FMUs (bundling, descriptions)."""
