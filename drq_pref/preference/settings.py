"""Preference learning's settings (paper Tables 9-12): the feedback sessions, the reward ensemble and its learner,
the query sampler and CER. The defaults are the DMC tasks'; a task or method file changes what it needs."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.settings import FINITE, NON_NEGATIVE_INT, POSITIVE, POSITIVE_INT, SWITCH, Check, \
    interval, one_of, or_null, section, setting, whole

SCOPES = ("heads", "critic")  # what CER's reset re-initialises
ORDERS = ("train_reset_retrain", "reset_train")  # the official code's | the paper's Algorithm 3
OPTIMIZER_STEPS = ("per_member", "joint")
INIT_MODES = ("fine_tune", "frozen")


def part(kind: str) -> Check:
    """A built-in's name or your own part's `module.path:Name` at one of preference learning's seams (the module
    is imported here): an unknown name, a module that does not import, a missing name stop here, in one line."""
    def test(key: str, value: Any) -> None:
        from drq_pref.preference.parts import SEAMS, factory

        if value not in SEAMS[kind].elsewhere:  # teacher=human: built by the run, not by the parts' loader
            factory(kind, value)
    return Check(test, f"no_such_{kind}", f"a built-in {kind} or module.path:Name (your own)")


def _head_layers() -> int:
    """The Linear layers CER's selective reset can re-initialise: the fewer of a Q head's and a reward head's,
    counted on the networks themselves (a few tiny layers, built here)."""
    from torch import nn

    from drq_pref.preference.reward import RewardMember
    from drq_pref.rl.networks import mlp

    count = lambda module: sum(isinstance(m, nn.Linear) for m in module.modules())  # noqa: E731
    return min(count(mlp(1, 1, 1)), count(RewardMember((3, 16, 16), 1, 1, 1).head))


def _reset_layers(key: str, value: Any) -> None:
    POSITIVE_INT(key, value)
    most = _head_layers()
    if value > most:
        raise DrqPrefError(f"cer.reset_layers must be at most {most}: a Q head and a reward head have {most} Linear "
                           f"layers to reset, got {value}")


@dataclass
class FirstSession:
    """The official code, after the first reward learning and relabel (every learned reward)."""

    reset_critic: bool = setting(True, "re-create the whole critic, its target and optimiser (without unsupervised "
                                 "pre-training this re-draws its initial weights)", SWITCH)
    updates: int = setting(100, "then run this many agent updates at once (the official code's reset_update), in place of that "
                           "step's own update", NON_NEGATIVE_INT)


@dataclass
class FeedbackSettings:
    max_feedback: int = setting(200, "total queries a run may ask", POSITIVE_INT)
    queries_per_session: int = setting(10, "queries a feedback session asks", POSITIVE_INT)
    every_frames: int = setting(30000, "frames between feedback sessions", POSITIVE_INT)
    segment: int = setting(50, "agent steps a segment (one side of a query)", POSITIVE_INT)
    first_session: FirstSession = section(FirstSession, "what follows the first session's reward learning")


@dataclass
class SemiSupervised:
    """SURF: confident pseudo-labels on unlabelled pairs."""

    enabled: bool = setting(False, "train on pseudo-labelled pairs too", SWITCH)
    ratio: int = setting(5, "mu: unlabelled pairs drawn per query each session (the official inv_label_ratio)",
                         POSITIVE_INT)
    batch_ratio: int = setting(1, "unlabelled pairs per labelled pair in a training minibatch (the official mu)",
                               POSITIVE_INT)
    threshold: float = setting(0.99, "tau: the confidence a pseudo-label needs", interval(0.5, 1, "[]"))
    weight: float = setting(0.1, "lambda: the pseudo-labels' share of the loss", interval(0, float("inf"), "[)"))


@dataclass
class RewardSettings:
    learned: bool = setting(False, "true: learn the reward from preferences; false: train on the environment's reward (drqv2)", SWITCH)
    ensemble_size: int = setting(3, "members of the reward ensemble", POSITIVE_INT)
    lr: float = setting(3e-5, "the members' Adam learning rate", POSITIVE)
    batch_size: int = setting(16, "labelled pairs a reward minibatch", POSITIVE_INT)
    hidden_dim: int = setting(256, "width of a member's MLP head", POSITIVE_INT)
    num_filters: int = setting(32, "the members' conv encoders' channels, as the agent's", POSITIVE_INT)
    epochs: int = setting(20, "most passes over the preference store each session", POSITIVE_INT)
    stop_accuracy: Optional[float] = setting(0.97, "end after an epoch above this accuracy, as the official code "
                                             "does", or_null(interval(0, 1, "(]"), "never"))
    learner: str = setting("bradley_terry", "who trains the ensemble on the store: bradley_terry | "
                           "module.path:Name (your own)", part("learner"), imports=True)
    pretrain_from: Optional[str] = setting(None, "a preference dataset (a folder or archive in the dataset "
                                           "format) the ensemble trains on before the first session, not "
                                           "counted against max_feedback",
                                           any_value="a path, read and checked as a dataset when the run starts")
    init_from: Optional[str] = setting(None, "another run's directory: start from its trained ensemble",
                                       any_value="a path, read and checked as a run directory when the run starts")
    init_mode: str = setting("fine_tune", "with init_from: train it on as usual (fine_tune) or keep it as it is "
                             "(frozen)", one_of(*INIT_MODES))
    optimizer_step: str = setting("per_member", "per_member: each member's minibatch is its own Adam step on the "
                                  "shared optimiser (the official code) | joint: one step for all members",
                                  one_of(*OPTIMIZER_STEPS))
    aug_ratio: int = setting(1, "tau: temporal crops per labelled pair", POSITIVE_INT)
    time_shift: int = setting(0, "steps stored on each side of a segment for temporal crops (a window of segment + 2 * time_shift)", NON_NEGATIVE_INT)
    time_crop: int = setting(0, "crops are segment +- time_crop long (at most time_shift)", NON_NEGATIVE_INT)
    image_shift: int = setting(0, "DrQ random-shift pad of reward-training frames (0: none, the paper's)",
                               NON_NEGATIVE_INT)
    semi_supervised: SemiSupervised = section(SemiSupervised, "SURF's pseudo-labels")


@dataclass
class SamplerSettings:
    name: str = setting("uniform", "which pairs a session asks about: uniform | disagreement | recent | pls | "
                        "module.path:Name (your own)", part("sampler"), imports=True)
    alpha: float = setting(1.0, "PLS's weight exponent", interval(0, float("inf"), "[)"))
    pool_scale: int = setting(10, "L: candidates per query", whole(1, why=": a session cannot ask for more queries "
                                                                       "than it has candidates"))
    query_buffer_episodes: int = setting(20, "the most recent episodes candidates are drawn from", POSITIVE_INT)


@dataclass
class CERSettings:
    enabled: bool = setting(False, "critic-exploited resets (PoLiCER)", SWITCH)
    rule: str = setting("cer", "the reset rule: cer (paper Algorithm 2) | module.path:Name (your own)",
                        any_value="read only with cer.enabled, when run/rules.parts_fit builds it (an unknown name "
                                  "stops the run there)")
    beta0: float = setting(25.0, "beta_0: the first Q threshold for a reset", FINITE)
    rho: float = setting(0.9, "the threshold's decay: beta_{i+1} = min(beta_i + delta rho^i, cap)",
                         interval(0, 1, "()"))
    delta: Optional[float] = setting("${cer_delta:${cer.delta_numerator},${task_name},${env_kwargs}}",
                                     "delta: the threshold's step (default: delta_numerator / |A|, paper C.2)",
                                     or_null(POSITIVE, "delta_numerator / |A|"))
    delta_numerator: float = setting(30.0, "delta's numerator", POSITIVE)
    max_replay_ratio: int = setting(4, "updates per step after a reset, at most", POSITIVE_INT)
    reset_layers: int = setting(3, "last Linear layers of each Q and reward head re-initialised",
                                Check(_reset_layers, 4, "a positive integer up to the heads' Linear layers"))
    threshold_cap: float = setting(100.0, "beta's ceiling", FINITE)
    scope: str = setting("heads", "heads: the last Linear layers of Q and reward heads, fresh Adam moments (the "
                         "paper's text) | critic: the official code's (whole critic, target and optimiser re-created)",
                         one_of(*SCOPES))
    order: str = setting("train_reset_retrain", "train_reset_retrain: train the reward, reset, train "
                         "again (the official code) | reset_train: reset first and train once (the "
                         "paper's Algorithm 3)", one_of(*ORDERS))
