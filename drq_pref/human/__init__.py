"""People in the loop: clips re-rendered for people, a label store, a web service, and the teacher that waits.

`HumanTeacher` fills the same teacher seam as the scripted B-Pref teachers; the teacher's settings (`settings.py`)
live here because `teacher.name=human` is this part's. May import `preference` (the teacher
seam), `rl` (the replay buffer the clips come from), `envs` (re-rendering) and `foundations`. Must not import
`run`: the run builds the human teacher, never the other way round.
"""
