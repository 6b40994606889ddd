"""The methods this project trains, in the paper's order (its tables and figures).

Each is a file `configs/method/<name>.yaml` that composes parts (sampler, teacher, reward learner, reset rule,
replay mixing); `tests/run/test_methods.py` checks that this list and those files agree."""
METHODS = ("drqv2", "pebble", "surf", "qpa", "policer")
