# @package _global_
# Paper Tables 8-12 (see ../shared/REFERENCE.md): DMC walker, 1M frames.
task_name: walker_walk
num_train_frames: 1000000
batch_size: 512
nstep: 1
stddev_schedule: 'linear(1.0,0.1,100000)'
