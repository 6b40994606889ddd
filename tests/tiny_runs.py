"""What the tests share: the tiny run settings and a trainer that stops itself, in one place (no test module
imports another for them)."""
import os
import signal

from drq_pref.run.compose import compose
from drq_pref.run.trainer import Trainer

# the first-run preset (configs/preset/quick.yaml): cartpole at action repeat 8, 125-step episodes, sessions at 1000
# and 2000 frames, 32-pixel frames (the update costs a third of an 84-pixel one, and every part is the same code at
# any size: the paper's 84 pixels run end to end in test_train_cli's Meta-World run, the networks at 84 in
# test_agent); without its video, which a test asks for by name
TINY = ["preset=quick", "save_video=false", "progress_bar=false"]

# the command line's own tests: action repeat 4 (250-step episodes), an evaluation every 1000 frames, the
# preference settings' defaults back
TINY_CLI = [*TINY, "action_repeat=4", "eval_every_frames=1000", "num_expl_steps=2000", "feedback.every_frames=30000",
            "feedback.segment=50", "feedback.max_feedback=200", "feedback.queries_per_session=10", "reward.epochs=20",
            "reward.ensemble_size=3", "reward.hidden_dim=256", "sampler.pool_scale=10"]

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
