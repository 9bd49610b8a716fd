"""Parameter studies: the YAML schema, designs (grid, zip, random, LHS, Sobol, product),
metrics, run backends (core simulator, co-simulation, peers) and the runner with its
local and Dask executors."""
