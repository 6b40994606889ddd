# @package _global_
# Paper Tables 8-12 (docs/fidelity.md): DMC walker, 1M frames.
defaults:
  - dmc
  - _self_
task_name: walker_walk
batch_size: 512
nstep: 1
stddev_schedule: 'linear(1.0,0.1,100000)'
# Paper Table 15: wall-clock hours for the full budget on an RTX 4090 + i9-13900KF.
paper_wallclock_hours: {drqv2: 3.47, pebble: 4.04, surf: 4.27, qpa: 4.26, policer: 5.88}
# What people labelling clips are asked to judge, in priority order (after the paper's human study, D.6).
teacher:
  human:
    criteria:
      - A walker that has fallen should get back up; prefer the one that stands up sooner.
      - When walking forward, prefer legs that alternate in step over limping or leaning on one leg.
      - Whether standing or walking, prefer the clip whose torso stays upright.
