"""When a feedback session runs: the one rule that the run's feedback session follows (`Feedback.due`) and the
cost model projects (`run/cost_model.Schedule`), so that a projection cannot drift from what a run does.

A session is due right after the seed frames, then `feedback.every_frames` after the last one, while the label
budget lasts; and it waits until the query buffer holds a complete episode at least a query window long
(segments never cross an episode's end)."""
from __future__ import annotations

import math
from typing import Iterable


def next_session_frame(num_seed_frames: int, every_frames: int, last_session_frame: float) -> float:
    """The first frame at which the next session may run."""
    return max(num_seed_frames, last_session_frame + every_frames)


def segments_held(episodes: Iterable[tuple[int, int]], window: int) -> bool:
    """A complete episode (first index, transitions) in the query buffer holds a window."""
    return any(n >= window for _, n in episodes)


def session_frames(num_seed_frames: int, every_frames: int, max_feedback: int, queries_per_session: int,
                   action_repeat: int, num_train_frames: int, episode_frames: int) -> list[int]:
    """The frames a run's sessions fall on when every episode lasts `episode_frames` (its first one ends there,
    and holds a window: `check_segment_fits`), as the loop meets them: on the frames a step reaches, before the
    budget's end."""
    frames, last, asked = [], -math.inf, 0
    while asked < max_feedback:
        due = max(next_session_frame(num_seed_frames, every_frames, last), episode_frames)
        frame = math.ceil(due / action_repeat) * action_repeat
        if frame >= num_train_frames:
            break
        frames.append(frame)
        last, asked = frame, asked + min(queries_per_session, max_feedback - asked)
    return frames
