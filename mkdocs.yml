# The documentation site: `mkdocs serve` to browse, `mkdocs build --strict` (in `make test`).
site_name: taylor-npc
docs_dir: docs
site_dir: site


nav:
  - Home: index.md
  - FMUs: fmus.md
  - System files: systems.md
  - Studies: studies.md
  - Command line: cli.md
  - Python API: api.md
  - Native twins: native.md
  - Derivation and errata: derivation.md
  - Performance: performance.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            filters: ["!^_"]
