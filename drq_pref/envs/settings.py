"""The environment's settings: which task, and how its pixels are made (`make_env` reads them)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional

from omegaconf import MISSING

from drq_pref.envs.rendering import RENDER_QUALITIES
from drq_pref.foundations.settings import POSITIVE, POSITIVE_INT, SWITCH, mapping, named, one_of, or_null, setting, \
    whole

IMAGE_MAX = 1024  # DrQ-v2's frames are 84 px; past this a frame stack of one step is tens of MB


def _resolve_task() -> Any:
    from drq_pref.envs import resolve_task

    return resolve_task


@dataclass
class EnvSettings:
    task_name: str = setting(MISSING, "the task: a DMC name (walker_walk), a Meta-World v3 name (window_open), "
                             "gym:ID or module.path:factory (set by task=...)",
                             named(_resolve_task, "no_such_task", "a task name"), imports=True)
    action_repeat: int = setting(2, "simulator steps per agent step (frames count simulator steps)", POSITIVE_INT)
    frame_stack: int = setting(3, "frames stacked into one observation", POSITIVE_INT)
    image_size: int = setting(84, "pixels of a square frame", whole(16, IMAGE_MAX, " (16 for the conv encoder)"))
    render_quality: str = setting("paper", "paper | fast: MSAA, shadows and reflections off (~10x faster on a CPU "
                                  "renderer)", one_of(*RENDER_QUALITIES))
    allow_software_rendering: bool = setting(False, "a run on a GPU whose frames Mesa draws in software stops at "
                                             "start unless true", SWITCH)
    env_kwargs: Dict[str, Any] = setting({}, "keyword arguments for gymnasium.make or your factory (task=gym:ID or "
                                         "task=module:factory)", mapping("{reset_noise_scale:0.1}"))
    reward_bound: Optional[float] = setting(None, "largest reward of one simulator step (it bounds Q "
                                            "for the divergence guard and scales the learned reward)", or_null(POSITIVE, "the suite's own: DMC 1, "
                                                                      "Meta-World 10, 1 elsewhere"))
