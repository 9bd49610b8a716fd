"""What knows FMI but not systems: reading model descriptions and FMU files, and building
the product's FMUs from the adapters in the top-level ``fmu_src/`` and ``plants/``."""
