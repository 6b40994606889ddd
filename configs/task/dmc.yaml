# @package _global_
# Any DMC suite task with DrQ-v2's defaults: `drq-pref-train task=hopper_hop` selects this file and sets
# task_name=hopper_hop (the entry point does that rewrite for names that have no file of their own).
task_name: ???
num_train_frames: 1000000
batch_size: 256
nstep: 3
stddev_schedule: 'linear(1.0,0.1,500000)'
feedback: {max_feedback: 200, queries_per_session: 10, every_frames: 30000, segment: 50}
reward: {epochs: 20, time_shift: 2, time_crop: 2, semi_supervised: {ratio: 5, weight: 0.1}}
cer: {max_replay_ratio: 4}
