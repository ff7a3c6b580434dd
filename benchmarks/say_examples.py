"""`vad say` on ten varied sentences: the inferred VAD, its source, and what the simulated human perceives.

Prints the Markdown table of ``docs/language.md`` ("vad say on ten sentences"), one sentence per task
seed 0..9, each optimised with the shipped default VacuumBot model and executed in the pymunk world,
and writes the GIF and PNG strip of one of them.

``python -m benchmarks.say_examples [--figure docs/figures/say_get_out]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

SENTENCES = (
    "What a wonderful surprise, I love it!",
    "I miss her so much, everything feels empty.",
    "Get out of my way right now!",
    "I'm terrified something is hiding in the dark.",
    "The lake is still and I feel at peace.",
    "I'm so proud of what we built together.",
    "This meeting is dull and endless.",
    "We won! We actually won the final!",
    "I'm ashamed of how I treated you.",
    "Please take your time, there is no hurry.",
)
FIGURE_SENTENCE = 2


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--figure", type=Path, default=None, help="write FIGURE.gif and FIGURE.png")
    args = parser.parse_args(argv)

    import torch

    from vadcli.commands import say
    from vadcli.exports import write_gif_for, write_strip_for
    from vadcli.registry import load_robot
    from vadcli.sim.vacuumbot_world import execute

    torch.set_num_threads(1)
    robot = load_robot("vacuumbot")
    print("| sentence | inferred V A D | source | perceived V A D | solver | pymunk |")
    print("|---|---|---|---|---|---|")
    for seed, text in enumerate(SENTENCES):
        session, mapped = say.run(text, say.SayOptions(task_seed=seed))
        traj = session.trajectories[0].trajectory
        perceived = robot.perceive(traj).as_array()
        solve = traj.solve
        assert solve is not None
        reached = execute(traj).reached_dust
        inferred = " ".join(f"{x:+.2f}" for x in mapped.vad.as_array())
        seen = " ".join(f"{x:+.2f}" for x in perceived)
        status = f"{solve.status}, {'reached' if solve.success else 'NOT reached'}"
        print(
            f"| {text} | {inferred} | {mapped.backend} | {seen} | {status} | "
            f"{'reached' if reached else 'missed'} |"
        )
        if args.figure is not None and seed == FIGURE_SENTENCE:
            v, a, d = mapped.vad.as_array()
            caption = f'"{text[:40]}" V{v:+.2f} A{a:+.2f} D{d:+.2f}'
            write_gif_for("vacuumbot", traj, args.figure.with_suffix(".gif"), caption=caption)
            write_strip_for("vacuumbot", traj, args.figure.with_suffix(".png"), caption=caption)


if __name__ == "__main__":
    main()
