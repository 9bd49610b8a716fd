"""The paper: models, gains, laws, observer, references, sampled controllers, plant
integration, scenarios, presets and the core closed-loop simulator.

numpy and scipy only: nothing here knows FMI, YAML, MCAP, plots or Dask, and nothing
here imports from another ``taylor_npc`` package (an import-linter contract in
``pyproject.toml``, checked by ``make test``). Every FMU bundles this package.
"""
