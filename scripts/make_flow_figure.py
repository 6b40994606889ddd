"""The figure of how a run flows: the parts of one training step and the data between them (docs/design.md).

    python scripts/make_flow_figure.py --out docs/run_flow.png
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

# (x, y, label, module, colour): the parts, left to right as a step runs
BOXES = {
    "env": (0.8, 3.2, "environment", "envs/: EGL render,\naction repeat, frame stack", "#dbe9f6"),
    "trainer": (3.4, 3.2, "trainer", "run/trainer.py: DrQ-v2's loop", "#e8e8e8"),
    "replay": (6.0, 3.2, "replay buffer", "rl/replay.py: frames once,\nstacked at sample time", "#dbe9f6"),
    "agent": (8.6, 3.2, "DrQ-v2 agent", "rl/agent.py: encoder,\nactor, critic", "#dbe9f6"),
    "source": (6.0, 1.4, "reward source", "rl/reward_source.py (the seam):\nPreferenceReward", "#fde7c8"),
    "session": (3.4, 1.4, "feedback session", "preference/feedback.py:\nsample, label, train, relabel, CER",
                "#fde7c8"),
    "teacher": (0.8, 1.4, "teacher", "B-Pref scripted, or people\nin a browser (human/)", "#fde7c8"),
    "ensemble": (8.6, 1.4, "reward ensemble", "preference/reward.py:\nBradley-Terry members", "#fde7c8"),
}
# (start, end, label, bend, dashed): from box edge to box edge
ARROWS = [((1.85, 3.2), (2.35, 3.2), "TimeStep", 0.0, False),
          ((4.45, 3.3), (4.95, 3.3), "store", 0.0, False),
          ((7.05, 3.3), (7.55, 3.3), "batch", 0.0, False),
          ((8.6, 3.65), (3.4, 3.65), "action", 0.18, False),
          ((3.9, 2.75), (5.6, 1.85), "before a step, at\nan episode's end", 0.0, False),
          ((4.95, 1.4), (4.45, 1.4), "when due", 0.0, False),
          ((2.35, 1.55), (1.85, 1.55), "clip pairs", 0.0, False),
          ((1.85, 1.25), (2.35, 1.25), "labels", 0.0, False),
          ((3.4, 0.95), (8.6, 0.95), "trains it on the labels", 0.18, False),
          ((8.2, 1.85), (6.5, 2.75), "relabelled\nrewards", 0.0, False),
          ((3.1, 1.85), (8.3, 2.75), "CER: reset heads", 0.0, True)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/run_flow.png"))
    args = parser.parse_args()
    fig, ax = plt.subplots(figsize=(12, 5.2))
    ax.set_xlim(-0.6, 10.2)
    ax.set_ylim(0.1, 4.5)
    ax.axis("off")
    for x, y, label, module, colour in BOXES.values():
        ax.add_patch(FancyBboxPatch((x - 1.05, y - 0.45), 2.1, 0.9, boxstyle="round,pad=0.05", fc=colour, ec="#555"))
        ax.text(x, y + 0.18, label, ha="center", va="center", fontsize=10, weight="bold")
        ax.text(x, y - 0.17, module, ha="center", va="center", fontsize=7.2)
    for start, end, label, bend, dashed in ARROWS:
        ax.add_patch(FancyArrowPatch(start, end, connectionstyle=f"arc3,rad={bend}", arrowstyle="-|>",
                                     mutation_scale=12, color="#333", linestyle="--" if dashed else "-"))
        if label:
            x, y = (start[0] + end[0]) / 2, (start[1] + end[1]) / 2
            horizontal = start[1] == end[1]
            y += (0.16 if horizontal and abs(start[0] - end[0]) < 1 else 0.0) + (
                0.45 if bend and start[1] > 2 else -0.45 if bend else 0.0)
            ax.text(x, y, label, ha="center", va="center", fontsize=7.5, color="#333",
                    bbox={"fc": "white", "ec": "none", "pad": 1})
    ax.text(4.7, 4.35, "one training step: act, update, step, store; a feedback session runs before the step it "
            "falls on", ha="center", fontsize=9, style="italic")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
