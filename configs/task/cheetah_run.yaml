# @package _global_
# Paper Tables 8-12: DMC cheetah, n-step 3, batch 256 and the slower exploration decay (DrQ-v2's own), five times
# walker's feedback.
defaults:
  - dmc
  - _self_
task_name: cheetah_run
feedback: {max_feedback: 1000, queries_per_session: 50}
reward: {time_shift: 5, time_crop: 5, semi_supervised: {weight: 1.0}}
# Paper Table 15: wall-clock hours for the full budget on an RTX 4090 + i9-13900KF.
paper_wallclock_hours: {drqv2: 2.53, pebble: 3.21, surf: 4.36, qpa: 3.28, policer: 4.68}
# What people labelling clips are asked to judge, in priority order.
teacher:
  human:
    criteria:
      - Prefer the cheetah that runs forward (to the right) faster.
      - At similar speed, prefer a running gait over flipping, sliding on its back or hopping in place.
