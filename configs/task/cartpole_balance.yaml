# @package _global_
# DrQ-v2 easy-task defaults (its published curve is in ../shared/anchors): the learning check.
task_name: cartpole_balance
num_train_frames: 1000000
batch_size: 256
nstep: 3
stddev_schedule: 'linear(1.0,0.1,100000)'
