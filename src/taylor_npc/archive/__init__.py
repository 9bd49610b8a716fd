"""The run archive: one MCAP file per run (signals, parameters, metrics, provenance) and
the study index, read and written without knowing any runner."""
