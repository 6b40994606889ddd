# @package _global_
# Any Meta-World v3 task with window_open's settings (paper Tables 8-12): `drq-pref-train task=drawer_open`
# selects this file.
task_name: ???
num_train_frames: 800000
batch_size: 512
nstep: 1
stddev_schedule: 'linear(1.0,0.1,100000)'
feedback: {max_feedback: 800, queries_per_session: 20, every_frames: 10000, segment: 25}
reward: {epochs: 40, time_shift: 2, time_crop: 2, semi_supervised: {ratio: 10}}
cer: {max_replay_ratio: 2}
