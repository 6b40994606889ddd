# drq-pref-train's defaults. Keys follow DrQ-v2's own config; the task group sets the paper's per-task values.
# Order: these defaults, then the task's values, then the method's (a method may switch a task value off).
defaults:
  - settings_schema        # the types of every key (drq_pref/run/settings.py); the values are below
  - _self_
  - task: walker_walk
  - method: drqv2
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: stdout

# environment
action_repeat: 2
frame_stack: 3
image_size: 84
render_quality: paper   # paper | fast (MSAA, shadows and reflections off: ~10x faster on a CPU renderer)
allow_software_rendering: false  # a run on a GPU whose frames Mesa draws in software stops at start unless true
env_kwargs: {}           # task=gym:ID or task=module:factory: keyword arguments for gymnasium.make or the factory
reward_bound: null       # largest reward of one simulator step (the guard's Q bound, R-hat's scale); null: the
                         # suite's own (DMC 1, Meta-World 10), 1 for any other environment
# schedule
num_seed_frames: 4000
eval_every_frames: 10000
num_eval_episodes: 10
checkpoint_every_frames: 50000   # 0: no checkpoint at all, not even at the end or on a stop (benchmarks)
# replay
replay_buffer_size: 1000000
replay_device: auto      # auto: mirror the columns a batch reads on a GPU when they fit in half its free memory | host | device
discount: 0.99
# agent (DrQ-v2, paper Table 8)
lr: 1e-4
feature_dim: 50
hidden_dim: 1024
num_filters: 32          # the conv encoder's channels (DrQ-v2's 32); fewer: not the paper's network, for quick runs
critic_target_tau: 0.01
num_expl_steps: 2000
update_every_steps: 2
stddev_clip: 0.3
# preference learning (paper Tables 9-12; the task and method files set the per-task values)
feedback:
  max_feedback: 200        # total queries a run may ask
  queries_per_session: 10
  every_frames: 30000
  segment: 50              # agent steps a segment
  first_session:           # the official code, after the first reward learning and relabel (every learned reward):
    reset_critic: true     # re-create the whole critic, its target and optimiser (without unsupervised
                           # pre-training the critic is still untrained here: this re-draws its initial weights) ...
    updates: 100           # ... then run this many agent updates at once (its reset_update), in place of that
                           # step's own update
reward:
  learned: false           # false: learn from the environment's reward (drqv2)
  ensemble_size: 3
  lr: 3e-5
  batch_size: 16
  hidden_dim: 256
  num_filters: 32          # the reward members' conv encoders, as the agent's
  epochs: 20               # most passes over the preference store each session ...
  stop_accuracy: 0.97      # ... ending after an epoch above this accuracy, as the official code does (null: never)
  learner: bradley_terry   # who trains the ensemble on the store: bradley_terry | module.path:Name (your own)
  pretrain_from: null      # a preference dataset (docs/dataset.md) the ensemble trains on before the first session
                           # (its labels logged apart, not counted against feedback.max_feedback)
  init_from: null          # another run's directory: start from its trained ensemble ...
  init_mode: fine_tune     # ... and train it on as usual (fine_tune) or keep it as it is (frozen)
  optimizer_step: per_member  # per_member: each member's minibatch is its own Adam step on the shared optimiser,
                           # whose other members' zeroed gradients take momentum-only steps (the official code
                           # under torch 1.11) | joint: one step for all members
  aug_ratio: 1             # tau: temporal crops per labelled pair
  time_shift: 0            # a stored segment's window is segment + 2 * time_shift
  time_crop: 0             # crops are segment +- time_crop long
  image_shift: 0           # DrQ random-shift pad applied to reward-training frames (0 = none, the paper's setting)
  semi_supervised:         # SURF: confident pseudo-labels on unlabelled pairs
    enabled: false
    ratio: 5               # mu: unlabelled pairs drawn per query each session (the official inv_label_ratio)
    batch_ratio: 1         # unlabelled pairs per labelled pair in a training minibatch (the official mu)
    threshold: 0.99
    weight: 0.1            # lambda
sampler:
  name: uniform            # uniform | disagreement | recent | pls | module.path:Name (your own)
  alpha: 1.0               # PLS weight exponent
  pool_scale: 10           # L: candidates per query
  query_buffer_episodes: 20
teacher:
  name: oracle             # oracle | mistake | noisy | skip | myopic | equal (B-Pref) | human (a browser page) |
                           # module.path:Name (your own)
  human:                   # teacher=human (drq_pref/human/): people label clips while training waits
    serve: true            # start the label service in the trainer; false: run `drq-pref-label RUN_DIR` yourself
    host: 127.0.0.1        # any other address requires a token
    port: 8765             # 0 picks a free port
    token: null            # null: none on loopback, a random one elsewhere (printed in the page's address)
    clip_size: 256         # pixels of one view in the clips people see (re-rendered from simulator states)
    render_quality: paper
    fps: 20                # a 50-step segment plays in 2.5 s, as in the paper's human study
    poll_seconds: 0.5
    labels_per_pair: 1     # k: each pair is shown to k different annotators; its target is their majority
    criteria: [Prefer the clip that does the task better., "If both do it equally well (or badly), choose equal."]
cer:
  enabled: false
  rule: cer                # the reset rule: cer (paper Algorithm 2) | module.path:Name (your own)
  beta0: 25
  rho: 0.9
  delta: ${cer_delta:${cer.delta_numerator},${task_name},${env_kwargs}}  # δ = delta_numerator / |A| (paper C.2)
  delta_numerator: 30
  max_replay_ratio: 4
  reset_layers: 3
  threshold_cap: 100
  scope: heads             # heads: last Linear layers of Q and reward heads, fresh Adam moments (the paper's
                           # text) | critic: the official code's reset (whole critic, target and optimiser
                           # re-created; reward heads re-initialised, their Adam moments kept)
  order: train_reset_retrain  # official: train the reward as every session, then reset and train it again |
                           # reset_train: reset first and train once (the paper's Algorithm 3 order)
replay_mixing:
  recent_ratio: 0.0        # QPA's omega: each sample comes from the most recent episodes with this probability
  recent_episodes: 10
  until: feedback_end      # feedback_end: uniform replay once the last session has passed (official QPA) | run_end

# guarded training (drq_pref/run/guards.py): what a NaN, a critic past the reward bound or a stuck reward model does
on_divergence: train_on    # train_on: log it to divergence.csv, warn in one line and train on, as the official code
                           # (a reproduction keeps every seed's curve) | stop | rollback (to the last checkpoint,
                           # with fresh random draws)
guard:
  q_margin: 1.5            # |Q| may reach q_margin * max step reward / (1 - discount)
  max_rollbacks: 3
  min_reward_acc: 0.5      # a session's reward accuracy on its own labels at or below this is "poor" ...
  reward_patience: 3       # ... and this many poor sessions in a row is divergence

paper_wallclock_hours: {}  # paper Table 15 (set by the paper's three tasks); read by drq-pref-wallclock

# runtime
seed: 1
device: auto            # auto: cuda when present
precision: auto         # auto = fp32 everywhere, as the official code (no autocast) | fp32 | bf16 (opt-in speed:
                        # autocast, the values a network hands on as data kept in fp32; slow where emulated)
tf32: true              # CUDA: TF32 in fp32 matmuls and cuDNN convolutions, torch 1.11's defaults, under which the
                        # official code ran (false: strict fp32); both flags go into run_info.json
channels_last: true
compile: false          # torch.compile the encoder, actor and critics (first updates take a minute to compile)
num_threads: null       # torch CPU threads; null keeps torch's default
deterministic: false    # true: torch's deterministic algorithms, so a resumed run repeats an unbroken one
metrics_every_updates: null  # read agent update metrics every N updates (null: 1 on a CPU, 32 on a GPU)
tune_malloc: true       # keep freed memory in glibc's heap (faster CPU updates; see drq_pref/run/allocator.py)
run_dir: runs/${task_name}/${method.name}/seed_${seed}   # unless given: hydra.run.dir=D (one run) writes to D, and a
                                                         # sweep (-m) job to its own directory
resume: false           # in a sweep: true wherever the job's directory holds a checkpoint (a requeued job)
use_tb: false
use_wandb: false        # Weights & Biases beside TensorBoard (pip install -e '.[wandb]'): the same scalars, eval videos
wandb:
  project: drq_pref
  entity: null
  mode: auto            # auto: online with an API key and W&B reachable, else offline (RUN_DIR/wandb, wandb sync)
save_video: false
progress_bar: true

hydra:
  run:
    dir: .
  sweep:                   # -m: each run in <dir>/<subdir>, which becomes its run_dir
    dir: sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${task_name}/${method.name}/seed_${seed}
  output_subdir: null
  job:
    chdir: false
