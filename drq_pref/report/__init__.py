"""`drq-pref-report SWEEP_DIR`: what a sweep's runs say, as the paper shows it (runs.py → aggregates.py,
figures.py → the markdown in cli/report.py).

Reads run directories as data (checkpoint metadata, CSV logs, run_info.json, a label store read-only); never
trains or loads a model. May import `run` (checkpoint metadata, the list of methods), `human` (reading a label
store, people's agreement) and `foundations`; nothing imports it but `cli`.
"""
