"""What the tests share: the tiny run settings and a trainer that stops itself, in one place (no test module
imports another for them)."""
import os
import signal

from drq_pref.run.compose import compose
from drq_pref.run.trainer import Trainer

# cartpole with action repeat 8: 125-step episodes; sessions at 1000 and 2000 frames
# 32-pixel frames: the update costs a third of an 84-pixel one, and every part is the same code at any size (the
# paper's 84 pixels run end to end in test_train_cli's Meta-World run, the networks at 84 in test_agent)
TINY = ["task=cartpole_balance", "action_repeat=8", "num_train_frames=2500", "num_seed_frames=1000",
        "batch_size=16", "feature_dim=16", "hidden_dim=32", "eval_every_frames=100000", "num_eval_episodes=1",
        "checkpoint_every_frames=1000", "render_quality=fast", "replay_buffer_size=5000", "progress_bar=false",
        "num_threads=1", "num_expl_steps=100", "feedback.every_frames=1000", "feedback.segment=10",
        "feedback.max_feedback=8", "feedback.queries_per_session=3", "reward.epochs=1", "reward.ensemble_size=2",
        "reward.hidden_dim=16", "sampler.pool_scale=2", "precision=fp32", "image_size=32",
        "num_filters=8", "reward.num_filters=8"]

# the command line's own tests: action repeat 4 (250-step episodes), an evaluation every 1000 frames, no preference
# settings of their own
TINY_CLI = ["task=cartpole_balance", "action_repeat=4", "num_seed_frames=1000", "batch_size=16", "feature_dim=16",
            "hidden_dim=32", "eval_every_frames=1000", "num_eval_episodes=1", "checkpoint_every_frames=1000", "render_quality=fast",
            "replay_buffer_size=5000", "progress_bar=false", "num_threads=1", "precision=fp32", "image_size=32",
            "num_filters=8", "reward.num_filters=8"]

# an exact-resume PoLiCER run: temporal augmentation, a forced reset at the second session, evaluations at 800
RESUME_FRAMES = 2500
POLICER = [*TINY, "reward.aug_ratio=2", "reward.time_shift=1", "reward.time_crop=1",
           "cer.beta0=-1000", "deterministic=true", "num_eval_episodes=1", "eval_every_frames=800",
           f"num_train_frames={RESUME_FRAMES}"]


def config(run_dir, *extra, method="policer"):
    """The composed config of the exact-resume run (POLICER), of `method`, in `run_dir`."""
    return compose([*POLICER, f"method={method}", f"run_dir={run_dir}", *extra], check=False)


class StopAt(Trainer):
    """Sends itself SIGTERM after the step that reaches `frame`, as a cluster would before pre-emption."""

    stop_frame = -1
    stop_signal = signal.SIGTERM

    def _train_step(self, time_step):
        time_step = super()._train_step(time_step)
        if self.frame == self.stop_frame:
            os.kill(os.getpid(), self.stop_signal)
        return time_step
