"""Clips people can judge: a segment re-rendered from its stored simulator states at a human size, not the
agent's 84x84 frames blown up (an environment that keeps no simulator state leaves only those: then they are
what people see, enlarged pixel for pixel). A clip is one JPEG filmstrip (frames side by side), so the page can play two
clips in lockstep from one timer and needs no video codec."""
from __future__ import annotations

import cv2
import numpy as np

from drq_pref.envs import PixelEnv
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.rl.replay import ReplayBuffer


def render_clip(env: PixelEnv, buffer: ReplayBuffer, start: int, length: int, size: int) -> np.ndarray:
    """(length, H, W, 3): the state each of the segment's `length` actions led to."""
    if not getattr(env, "rerenders", True) or buffer.physics is None:
        (frames,) = buffer.window(start, length, "frame")
        return np.stack([cv2.resize(np.ascontiguousarray(f.transpose(1, 2, 0)), (size, size),
                                    interpolation=cv2.INTER_NEAREST) for f in frames])
    scene = buffer.scenes.get(buffer.episode_start(start))
    if scene is None:
        raise DrqPrefError(f"the episode of segment {start} is no longer held in the replay buffer")
    (states,) = buffer.window(start, length, "physics")
    return np.stack([env.render_state(state, scene, size) for state in states])


def write_filmstrip(frames: np.ndarray, folder: Folder, name: str, quality: int = 88) -> None:
    """Frames left to right in one JPEG, written to a temporary name and renamed: never half a file."""
    strip = np.concatenate(list(frames), axis=1)
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(strip, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise DrqPrefError(f"could not encode clip {folder / name}")
    folder.write(name, data.tobytes())  # on disk before the session that shows it is published


CLIP_BYTES = 64 << 20  # a 50-frame strip of 512 px views is a few MB


def readable_clip(folder: Folder, name: str) -> bool:
    """A clip the page can show: a regular file of its own (never a link), and a JPEG that decodes."""
    if folder.kind(name) != "file":
        if folder.kind(name) is not None:
            folder.remove(name)  # a link or a folder where a clip goes: made again, nothing read through it
        return False
    try:
        data = folder.read_bytes(name, CLIP_BYTES)
    except DrqPrefError:
        return False
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) is not None

