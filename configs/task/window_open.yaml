# @package _global_
# Paper Tables 8-12: Meta-World window-open-v3, 0.8M frames, seen from corner4.
defaults:
  - metaworld
  - _self_
task_name: window_open
# Paper Table 15: wall-clock hours for the full budget on an RTX 4090 + i9-13900KF.
paper_wallclock_hours: {drqv2: 7.24, pebble: 8.77, surf: 11.45, qpa: 8.22, policer: 9.35}
# What people labelling clips are asked to judge, in priority order (after the paper's human study, D.6).
# The clips show the corner view above the top-down view.
teacher:
  human:
    criteria:
      - While the window is still closed, prefer the arm whose gripper gets nearer to the handle.
      - Once the handle is touched, prefer sliding it to the left until the window is fully open (corner view).
      - All along, prefer smooth, direct motion over jitter and detours.
