# @package _global_
# Any DMC suite task with DrQ-v2's defaults (the settings' own): `drq-pref-train task=hopper_hop` selects this
# file and sets task_name=hopper_hop (the entry point does that rewrite for names that have no file of their own).
# The paper's DMC tasks inherit it.
task_name: ???
reward: {time_shift: 2, time_crop: 2}
