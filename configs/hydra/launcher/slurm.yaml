# @package hydra.launcher
# `drq-pref-train -m hydra/launcher=slurm ...`: one SLURM job per run, through submitit. Edit for your cluster.
# A job that is pre-empted or reaches its time limit gets SIGUSR2 `signal_delay_s` before the end: the trainer
# checkpoints, submitit requeues the job, and the requeued job resumes from that checkpoint (up to
# `max_num_timeout` times).
defaults:
  - submitit_slurm
  - _self_
partition: null            # your GPU partition
account: null
qos: null
timeout_min: 1440          # per job; a longer run continues in its requeued jobs
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 64
nodes: 1
tasks_per_node: 1
signal_delay_s: 180        # time to write a checkpoint (the replay buffer is several GB at 1M frames)
max_num_timeout: 20
array_parallelism: 150
setup: []                  # shell lines run before each job, e.g. ["module load cuda"]
additional_parameters: {}  # any other sbatch option, e.g. {constraint: a100}
