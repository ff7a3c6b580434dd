"""Default style models shipped with vad, trained by vad's own code from simulated-human labels.

`make default-models` (``python -m vadcli.default_models``) reproduces them: the teaching loop with the
simulated human as teacher (active learning, 4 rounds x 20 queries, seed 0), then training on all 80
labels. They let ``vad say`` and ``vad generate`` work on a fresh install without a model argument;
they know what the *simulated* human perceives, not what a person does.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vadcli.errors import PreconditionError
from vadcli.session.model import ModelRecord

FOLDER = Path(__file__).parent / "data" / "default_models"


def default_model_path(robot: str) -> Path:
    return FOLDER / f"{robot}.h5"


def load_default_model(robot: str) -> ModelRecord:
    from vadcli.session.io import read_session

    path = default_model_path(robot)
    if not path.exists():
        raise PreconditionError(f"no default model is shipped for robot {robot!r}; pass --model M.h5")
    model = read_session(path).model
    if model is None:
        raise PreconditionError(f"{path}: holds no model")
    return model


def build(robot: str, rounds: int = 4, batch: int = 20, seed: int = 0) -> Path:
    from vadcli.commands import label, query, train
    from vadcli.session.io import write_session
    from vadcli.session.model import Session

    sessions: list[Session] = []
    model = None
    trained = None
    for round_index in range(rounds):
        options = query.QueryOptions(
            robot=robot, batch=batch, strategy="active", seed=seed, round=round_index
        )
        queries = query.run(sessions, options, model=model)
        sessions.append(label.run_simulated(queries, label.LabelOptions()))
        trained = train.run(sessions, train.TrainOptions(seed=seed))
        model = trained.model
        print(f"{robot}: round {round_index + 1}/{rounds} done ({len(sessions) * batch} labels)")
    assert trained is not None
    FOLDER.mkdir(parents=True, exist_ok=True)
    path = default_model_path(robot)
    note = {"purpose": "default model", "teacher": "simulated human", "rounds": rounds, "batch": batch}
    write_session(trained.with_history("default-model", options=note, seed=seed), path)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", action="append", default=None)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    for robot in args.robot or ["vacuumbot"]:
        print(f"wrote {build(robot)}")


if __name__ == "__main__":
    main()
