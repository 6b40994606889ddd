# @package _global_
# Paper Tables 8-12: DMC cheetah, n-step 3, batch 256, slower exploration decay.
task_name: cheetah_run
num_train_frames: 1000000
batch_size: 256
nstep: 3
stddev_schedule: 'linear(1.0,0.1,500000)'
