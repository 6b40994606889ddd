# drq-pref-train's defaults. Keys follow DrQ-v2's own config; the task group sets the paper's per-task values.
defaults:
  - task: walker_walk
  - method: drqv2
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: stdout

# environment
action_repeat: 2
frame_stack: 3
image_size: 84
render_quality: paper   # paper | fast (MSAA, shadows and reflections off: ~10x faster on a CPU renderer)
# schedule
num_seed_frames: 4000
eval_every_frames: 10000
num_eval_episodes: 10
checkpoint_every_frames: 50000
# replay
replay_buffer_size: 1000000
discount: 0.99
# agent (DrQ-v2, paper Table 8)
lr: 1e-4
feature_dim: 50
hidden_dim: 1024
critic_target_tau: 0.01
num_expl_steps: 2000
update_every_steps: 2
stddev_clip: 0.3
# runtime
seed: 1
device: auto            # auto: cuda when present
precision: fp32         # fp32 | bf16 (autocast; uses AMX on CPUs that have it)
channels_last: true
num_threads: null       # torch CPU threads; null keeps torch's default
tune_malloc: true       # keep freed memory in glibc's heap (faster CPU updates; see drq_pref/allocator.py)
run_dir: runs/${task_name}/${method.name}/seed_${seed}
resume: false
use_tb: false
save_video: false
progress_bar: true

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
