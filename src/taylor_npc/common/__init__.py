"""Small pieces shared by the layers above the paper's control package: the run-result
type with its strict-JSON helpers, and the YAML loader that keeps line marks (under both
system files and study files). Imports nothing else of ``taylor_npc``."""
