# @package _global_
# DrQ-v2 easy-task defaults: the learning check.
defaults:
  - dmc
  - _self_
task_name: cartpole_balance
stddev_schedule: 'linear(1.0,0.1,100000)'
# What people labelling clips are asked to judge.
teacher:
  human:
    criteria:
      - Prefer the pole that stays upright, with the cart near the middle of the track.
