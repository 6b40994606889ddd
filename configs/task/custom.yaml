# @package _global_
# Your own task: `drq-pref-train task=gym:InvertedPendulum-v5` (any Gymnasium env id) or
# `task=my.module:make_env` (a factory returning a Gymnasium env or a dm_control environment) selects this file
# and sets task_name to what was typed. DrQ-v2's DMC defaults; keyword arguments go in env_kwargs, the largest
# reward of one simulator step in reward_bound (null: 1).
defaults:
  - dmc
  - _self_
