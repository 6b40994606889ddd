# @package _global_
# DrQ-v2 easy-task defaults: the learning check.
task_name: cartpole_balance
num_train_frames: 1000000
batch_size: 256
nstep: 3
stddev_schedule: 'linear(1.0,0.1,100000)'
feedback: {max_feedback: 200, queries_per_session: 10, every_frames: 30000, segment: 50}
reward: {epochs: 20, time_shift: 2, time_crop: 2, semi_supervised: {ratio: 5, weight: 0.1}}
cer: {max_replay_ratio: 4}
# What people labelling clips are asked to judge.
teacher:
  human:
    criteria:
      - Prefer the pole that stays upright, with the cart near the middle of the track.
