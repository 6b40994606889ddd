"""Exact resume on the device at hand: a tiny deterministic policer run stopped by SIGTERM mid-episode and resumed
writes the same logs (wall-time columns aside) and ends with the same weights as the same run unbroken.

tests/run/test_resume.py checks this on the CPU; `scripts/device_check.sh` runs this on a GPU, where cuBLAS, cuDNN and
the device's RNG come in.

    python scripts/check_resume.py --device cuda --out resume_cuda.json
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import tempfile
from pathlib import Path

import torch
from _run_logs import clockless_logs

from drq_pref.foundations.machine import cpu_name
from drq_pref.foundations.preemption import RunStopped
from drq_pref.run.compose import compose
from drq_pref.run.trainer import Trainer

# the quick preset's tiny PoLiCER, with an evaluation inside the run, every augmentation and a CER reset at every
# session, so that a stop can land in each of them
RUN = ["preset=quick", "method=policer", "eval_every_frames=800", "save_video=false", "progress_bar=false",
       "reward.aug_ratio=2", "reward.time_shift=1", "reward.time_crop=1", "cer.beta0=-1000", "deterministic=true"]


class StopAt(Trainer):
    stop_frame = -1

    def _train_step(self, time_step):
        time_step = super()._train_step(time_step)
        if self.frame == self.stop_frame:
            os.kill(os.getpid(), signal.SIGTERM)
        return time_step


def config(run_dir: Path, *extra: str):
    return compose([*RUN, f"run_dir={run_dir}", *extra])


def weights(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().clone() for k, v in trainer.agent.state_dict()["critic"].items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--stops", type=int, nargs="+", default=[1480, 2008], help="frames to stop at")
    parser.add_argument("--out", type=Path)
    parser.add_argument("overrides", nargs="*", help="more settings for every run, after -- (a dry run's smaller "
                        "frames and networks)")
    args = parser.parse_args()
    extra = [f"device={args.device}", *args.overrides]
    with tempfile.TemporaryDirectory() as tmp:
        unbroken = Trainer(config(Path(tmp) / "unbroken", *extra))
        unbroken.train()
        stopped_dir = Path(tmp) / "stopped"
        for i, frame in enumerate(args.stops):
            trainer = StopAt(config(stopped_dir, *extra, f"resume={str(i > 0).lower()}"))
            trainer.stop_frame = frame
            try:
                trainer.train()
            except RunStopped:
                pass
        resumed = Trainer(config(stopped_dir, *extra, "resume=true"))
        resumed.train()
        expected, got = clockless_logs(Path(tmp) / "unbroken"), clockless_logs(stopped_dir)
        logs_equal = {name: got[name] == rows for name, rows in expected.items()}
        a, b = weights(unbroken), weights(resumed)
        weights_equal = all(torch.equal(a[k], b[k]) for k in a)
    device = torch.device(unbroken.device)
    result = {"device": str(device), "device_name": torch.cuda.get_device_name(device) if device.type == "cuda"
              else cpu_name(), "stops": args.stops, "overrides": args.overrides, "logs_equal": logs_equal, "weights_equal": weights_equal,
              "exact": all(logs_equal.values()) and weights_equal}
    print(json.dumps(result, indent=1))
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    raise SystemExit(0 if result["exact"] else 1)


if __name__ == "__main__":
    main()
