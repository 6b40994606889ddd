"""The teacher's settings: a scripted one (`preference/teachers.py`, B-Pref's) or people labelling clips in a
browser (`human/`), whose page and service read the `human` section."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, List, Optional

from drq_pref.envs.rendering import RENDER_QUALITIES
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.settings import POSITIVE, POSITIVE_INT, SWITCH, Check, one_of, section, setting, whole
from drq_pref.preference.settings import part

CRITERIA = ["Prefer the clip that does the task better.", "If both do it equally well (or badly), choose equal."]


def _criteria(key: str, value: Any) -> None:
    if isinstance(value, str) or not hasattr(value, "__iter__") or not all(isinstance(c, str) for c in value):
        raise DrqPrefError(f"{key} must be a list of sentences, got {value!r}")


@dataclass
class HumanSettings:
    serve: bool = setting(True, "start the label service in the trainer; false: run `drq-pref-label RUN_DIR` "
                          "yourself", SWITCH)
    host: str = setting("127.0.0.1", "the address the service listens on",
                        any_value="an address; one other than loopback needs a token (the service refuses "
                                  "to start without)")
    port: int = setting(8765, "the service's port (0 picks a free one)", whole(0, 65535))
    token: Optional[str] = setting(None, "null: none on loopback, a random one elsewhere (printed in the page's "
                                   "address; never saved with the run)", any_value="a secret of the user's choosing", secret=True)
    clip_size: int = setting(256, "pixels of one view in the clips people see (re-rendered from simulator "
                              "states)", whole(32))
    render_quality: str = setting("paper", "the clips' render_quality", one_of(*RENDER_QUALITIES))
    fps: float = setting(20.0, "clip frames a second (a 50-step segment plays in 2.5 s, as the paper's study)",
                         POSITIVE)
    poll_seconds: float = setting(0.5, "how often the waiting trainer looks for new labels", POSITIVE)
    labels_per_pair: int = setting(1, "k: each pair is shown to k different annotators; its target is their "
                                   "majority", POSITIVE_INT)
    criteria: List[str] = setting(CRITERIA, "what people are asked to judge, in priority order (a task file "
                                  "words its own)", Check(_criteria, "not a list", "a list of sentences"))


@dataclass
class TeacherSettings:
    name: str = setting("oracle", "who labels: oracle | mistake | noisy | skip | myopic | equal (B-Pref) | human "
                        "(a browser page) | module.path:Name (your own)", part("teacher"), imports=True)
    human: HumanSettings = section(HumanSettings, "teacher=human: people label clips while training waits")
