# @package _global_
# A first run in about a minute on a 2-core CPU: pixel cartpole (any task or method composes with it:
# `preset=quick task=walker_walk method=policer`), 2,500 frames at action repeat 8, two feedback sessions of three
# queries, an evaluation with a video at the end, a checkpoint every 1,000 frames, networks and frames shrunk
# (32-pixel frames, 8 filters) so that every part runs in seconds. It shows the whole loop working, not learning:
# for that, see the cartpole step on the first-run page. Any key set here is overridden by naming it.
defaults:
  - override /task: cartpole_balance

action_repeat: 8
num_train_frames: 2500
num_seed_frames: 1000
num_expl_steps: 100
replay_buffer_size: 5000
batch_size: 16
feature_dim: 16
hidden_dim: 32
num_filters: 8
image_size: 32
render_quality: fast
precision: fp32
num_threads: 1
progress_bar: true
eval_every_frames: 100000
num_eval_episodes: 1
save_video: true
checkpoint_every_frames: 1000
feedback:
  every_frames: 1000
  segment: 10
  max_feedback: 8
  queries_per_session: 3
reward:
  epochs: 1
  ensemble_size: 2
  hidden_dim: 16
  num_filters: 8
sampler:
  pool_scale: 2
