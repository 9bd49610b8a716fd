"""Co-simulation: system files (components, connections, parameters), the fmpy master
that runs them, and SSP export for other masters (libcosim)."""
