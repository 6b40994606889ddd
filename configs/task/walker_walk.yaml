# @package _global_
# Paper Tables 8-12 (docs/fidelity.md): DMC walker, 1M frames.
task_name: walker_walk
num_train_frames: 1000000
batch_size: 512
nstep: 1
stddev_schedule: 'linear(1.0,0.1,100000)'
feedback: {max_feedback: 200, queries_per_session: 10, every_frames: 30000, segment: 50}
reward: {epochs: 20, time_shift: 2, time_crop: 2, semi_supervised: {ratio: 5, weight: 0.1}}
cer: {max_replay_ratio: 4}
# Paper Table 15: wall-clock hours for the full budget on an RTX 4090 + i9-13900KF.
paper_wallclock_hours: {drqv2: 3.47, pebble: 4.04, surf: 4.27, qpa: 4.26, policer: 5.88}
# What people labelling clips are asked to judge, in priority order (after the paper's human study, D.6).
teacher:
  human:
    criteria:
      - A walker that has fallen should get back up; prefer the one that stands up sooner.
      - When walking forward, prefer legs that alternate in step over limping or leaning on one leg.
      - Whether standing or walking, prefer the clip whose torso stays upright.
