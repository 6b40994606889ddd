"""Preference learning: a reward learned from preferences over clip pairs, and what PoLiCER adds.

Owns the pixel reward ensemble and its Bradley–Terry training (temporal augmentation, SURF's pseudo-labels),
relabelling, the preference store, the samplers (uniform, recent, disagreement, PLS = Algorithm 1), CER
(Algorithm 2), the scripted B-Pref teachers, the feedback session (Algorithm 3, lines 7–12) and when one is due
(`schedule.py`), `PreferenceReward`, preference learning as a reward source, preference datasets (`dataset.py`,
the format and its reading; `dataset_export.py`) and its settings' sections (`settings.py`).
May import `rl`, `envs` and `foundations`. Must not import `human` (people are one teacher among others, built by
the run) or `run`.
"""
