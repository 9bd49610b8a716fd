"""Figures and ``report.md`` from archived studies (the paper's Figs. 1-8, sweeps,
comparisons), Foxglove layouts, and the peers table."""
