"""`drq-pref-report SWEEP_DIR`: what a sweep's runs say, as the paper shows it (runs.py → aggregates.py,
figures.py → the markdown in cli/report.py)."""
