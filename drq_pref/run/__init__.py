"""The run: DrQ-v2's loop around the parts, and everything that makes it a run someone can trust.

Owns the trainer (the loop), the builder (settings → parts: the one place where the loop and preference learning
meet), run state and data-only checkpoints, logs, the progress display and the cost model behind its estimate
(with `warm_up.py`, the one-time costs paid before the clock),
divergence guards, the settings (the parts' sections composed and checked, `settings.py`; the rules between keys,
`rules.py`), the one way to compose a run (`compose.py`), the checkpoint's format and its migration
(`checkpoint_format.py`), what a run is handed from elsewhere (`reward_reuse.py`), what a run records of its
machine, and the list of methods.
May import `human`, `preference`, `rl`, `envs` and `foundations`. The trainer itself imports nothing of
`preference` or `human`: it reaches them only through its reward source.
"""
