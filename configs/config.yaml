# drq-pref-train's composition. Every key's default, type, range and meaning live in the code, in the sections of
# the parts that read them (drq_pref/*/settings.py; `drq-pref-train --help-settings` lists them all). The task
# file changes what a task needs (paper Tables 8-12), then the method file what a method needs.
defaults:
  - settings_schema        # the sections' defaults (drq_pref/run/settings.py)
  - _self_
  - task: walker_walk
  - method: drqv2
  - optional preset: null  # preset=quick: a first run in a minute (configs/preset/); after task and method, so it wins
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: stdout

hydra:
  run:
    dir: .
  sweep:                   # -m: each run in <dir>/<subdir>, which becomes its run_dir
    dir: sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${task_name}/${method.name}/seed_${seed}
  output_subdir: null
  job:
    chdir: false
