"""Foundations: what every part shares and none owns.

Owns the project's errors (`DrqPrefError`, one line for the person at the terminal), the phase timer, the machine's
facts (CPU flags, bf16 where native, TF32, why no CUDA), stop signals, and files that survive a crash (fsync'd
folders, append-only CSV logs), files from elsewhere read as data (`untrusted.py`), weights checked against the
network they are loaded into (`weights.py`), text people see (`text.py`: names checked, and escaped for a
terminal, Markdown and CSV), and the shape of a setting (`settings.py`: a field with its default,
type, range and meaning). It imports nothing of the package: every other part may import it.
"""
