"""`make_env(task_name, seed, ...)`: a pixel environment for a DMC or Meta-World task, any Gymnasium env, or an
environment a user's own factory builds.

Naming: DMC tasks are `<domain>_<task>` as in DrQ-v2 (`walker_walk`, `cheetah_run`, `ball_in_cup_catch`,
`quadruped_walk`). Meta-World tasks are their v3 names, with or without `-v3` and with `_` or `-`
(`window_open`, `window-open`, `window-open-v3` are the same task). `gym:<ID>` is a registered Gymnasium env,
`gymnasium.make(ID, render_mode="rgb_array", **env_kwargs)` (`gym:InvertedPendulum-v5`; env_kwargs may set
`max_episode_steps`). `<module.path>:<callable>` (a colon, no `gym:`) imports the module from sys.path
(PYTHONPATH) and calls the callable with `**env_kwargs`; it returns a `gymnasium.Env` (render_mode="rgb_array")
or a dm_control environment (a `dm_env.Environment` with `.physics`, e.g. `suite.load(...)` or a domain of one's
own). Custom envs need a continuous action space with finite bounds (the agent's [-1, 1] is rescaled to them)
and a time limit (a TimeLimit wrapper, a registered max_episode_steps, or dm_control's time_limit).

Seeds: a factory whose signature has a `seed` parameter that env_kwargs does not set is called with
`seed=<seed>` (`action_dim`, which builds the env once to read |A|, passes seed=0). Every Gymnasium env, from
`gym:` or a factory, is reset once with `reset(seed=seed)` (its action space seeded too) and later resets draw
from its own generator; a dm_control env from a factory without a seed parameter is seeded through
`env.task.random`, so a factory returning `suite.load(d, t)` runs as the suite task `d_t` with the same seed.

Reward bound (`max_reward`, the largest reward of one simulator step, the scale of R̂): 1 for DMC, 10 for
Meta-World, 1 for custom envs, which do not say; `reward_bound=<number>` overrides it for any task.

Short episodes: a custom env may end an episode before its time limit. A terminated episode's last step has
discount 0; a truncated one (the time limit) keeps discount 1. `episode_length` (the time limit over the action
repeat, rounded up) is then an upper bound, not every episode's length; a short time limit makes it small too
(`max_episode_steps=5` with action_repeat 2 is 3 agent steps), and a terminating step inside an action repeat
ends that agent step early. Whatever cuts fixed-length segments from episodes must allow for shorter ones.

Only MuJoCo-based envs (DMC, Meta-World, gymnasium's MuJoCo envs, dm_control factories) store simulator states:
they re-render clips at any size and resume exactly (`env.rerenders`, `env.exact_resume`); any other env's
steps carry no physics state (`TimeStep.physics` is None) and its clips come from the stored frames.

Modules: `tasks.py` (names, their suites, |A|), `make_env.py`, the sources (`dmc.py`, `metaworld.py`,
`gymnasium_source.py`, `factory.py`) behind `pixel_env.PixelEnv`, `rendering.py`, `timestep.py`, `trust.py`.
The environments part owns the simulators behind one `PixelEnv` (DMC, Meta-World, Gymnasium, factories), EGL
rendering and its quality settings, and `TimeStep`. May import `foundations` only; knows nothing of agents,
rewards learned or runs.
"""
from __future__ import annotations

from drq_pref.envs import rendering  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from drq_pref.envs.make_env import check_reward_bound, make_env
from drq_pref.envs.pixel_env import PixelEnv
from drq_pref.envs.tasks import action_dim, resolve_task, task_names
from drq_pref.envs.timestep import TimeStep

__all__ = ["action_dim", "check_reward_bound", "make_env", "resolve_task", "task_names", "PixelEnv", "TimeStep"]
