# @package hydra.launcher
# `drq-pref-train -m hydra/launcher=local ...`: submitit's local executor, every run of the sweep a process of
# its own on this machine (its logs in <sweep dir>/.submitit/). Edit to taste, or override on the command line.
defaults:
  - submitit_local
  - _self_
timeout_min: 4320
cpus_per_task: 1
gpus_per_node: 1    # every job sees GPU 0 (CUDA_VISIBLE_DEVICES=0); 0 would hide the GPU and train on the CPU
nodes: 1
tasks_per_node: 1
