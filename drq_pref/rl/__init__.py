"""The RL core: DrQ-v2 learning from pixels, as a library.

Owns the agent (shared encoder, actor, twin critic), its networks, the replay buffer (frames once, stacked when
sampled; its row convention lives in `replay.py` alone) with its device mirror and page-locked staging, replay
mixing (QPA's hybrid replay), evaluation episodes, update metrics, and the reward-source seam (`reward_source.py`:
what a loop asks of wherever its rewards come from; `RewardSource` is the environment's reward), a run's phases
(`phases.py`: seed, unsupervised, feedback, after; of feedback only where a session may fall), PEBBLE's
unsupervised pre-training (`unsupervised.py`), and the sections of its settings (`settings.py`).
May import `envs` and `foundations`. Knows nothing of preferences (`preference`, `human`) or of the run (`run`).
"""
