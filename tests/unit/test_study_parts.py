"""``vad study``'s parts without a server: study.toml written with comments and read back checked,
Krippendorff's alpha, the participants' registry and tokens, the label checks."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from tests.helpers import one_line_error, vad
from vadcli.errors import InvalidInputError, OutputError, PreconditionError
from vadcli.study import config, metrics
from vadcli.study.engine import check_text, check_vad
from vadcli.study.store import Registry, dashboard_secret


def test_study_toml_round_trip_with_comments(tmp_path: Path) -> None:
    settings = config.StudyConfig(
        rounds=3,
        queries_per_round=5,
        augment="mirror, shift",
        consent='Say "yes"\nor leave. \u00e9\u0007',
        completion_code="AB-12",
    )
    path = config.write(tmp_path / "s", settings)
    text = path.read_text()
    assert text.count("\n# ") >= len(config._COMMENTS)
    assert tomllib.loads(text)["consent"] == 'Say "yes"\nor leave. \u00e9\u0007'
    assert config.load(tmp_path / "s") == settings
    assert settings.augment_names() == ("mirror", "shift")
    options = settings.train_options(7)
    assert (options.seed, options.iterations, options.augment) == (
        7,
        settings.train_iterations,
        ("mirror", "shift"),
    )
    with pytest.raises(OutputError, match="exists already"):
        config.write(tmp_path / "s", settings)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("rounds = 0", "rounds must be a whole number from 1"),
        ("rounds = true", "rounds must be a whole number"),
        ("strategy = 'best'", "strategy must be one of"),
        ("robot = 'r2d2'", "unknown robot"),
        ("evaluation_emotions = 3", "evaluation_emotions must be 2, 4 or 6"),
        ("colour = 'red'", "unknown key 'colour'"),
        ("completion_url = 'javascript:alert(1)'", "completion_url must start with"),
        ("rounds = ", "not valid TOML"),
        ("augment = 'mirror,spin'", "augment: 'spin' is not a symmetry of this robot .it has: mirror, shift"),
        ("augment = 'mirror, mirror'", "augment names a symmetry twice"),
        ("augment = 3", "augment must be text"),
    ],
)
def test_bad_study_toml_is_one_line_naming_the_key(tmp_path: Path, text: str, fragment: str) -> None:
    (tmp_path / "study.toml").write_text(text + "\n")
    with pytest.raises(InvalidInputError, match=fragment) as caught:
        config.load(tmp_path)
    assert str(tmp_path / "study.toml") in str(caught.value)


def test_missing_study_folder_through_the_cli(tmp_path: Path) -> None:
    one_line_error(vad("study", "status", str(tmp_path / "nothing")), "no study.toml here")
    one_line_error(vad("study", "init", str(tmp_path / "s"), "--rounds", "0"), "rounds must be")


def test_krippendorff_alpha_interval_on_krippendorffs_example() -> None:
    # Krippendorff (2011), "Computing Krippendorff's alpha-reliability": 4 observers, 12 units,
    # interval alpha = 0.849 (the last unit has one value and is not pairable).
    observers = [
        [1, 2, 3, 3, 2, 1, 4, 1, 2, None, None, None],
        [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, None, 3],
        [None, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, None],
        [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, None],
    ]
    units = [[o[u] for o in observers if o[u] is not None] for u in range(12)]
    alpha = metrics.krippendorff_alpha_interval(units)  # type: ignore[arg-type]
    assert alpha == pytest.approx(0.849, abs=5e-4)


def test_krippendorff_alpha_small_cases() -> None:
    assert metrics.krippendorff_alpha_interval([[1, 2], [3, 4]]) == pytest.approx(
        0.7
    )  # by hand: 1 - 1/(40/12)
    assert metrics.krippendorff_alpha_interval([[1, 1], [3, 3], [-2, -2]]) == pytest.approx(1.0)
    assert metrics.krippendorff_alpha_interval([[1], [2]]) is None  # nothing pairable
    assert metrics.krippendorff_alpha_interval([[2, 2], [2, 2]]) is None  # no variation at all
    scattered = metrics.krippendorff_alpha_interval([[-1, 1], [1, -1], [-1, 1]])
    assert scattered is not None and scattered < 0  # worse than chance


def test_consistency_of_repeats() -> None:
    found = metrics.consistency([((0.0, 0.0, 0.0), (0.3, -0.4, 0.0)), ((1, 1, 1), (1, 1, 1))])
    assert found["repeats"] == 2
    assert found["distance"] == pytest.approx(0.25)
    assert found["valence"] == pytest.approx(0.15) and found["arousal"] == pytest.approx(0.2)


def test_registry_tokens_and_prolific_return(tmp_path: Path) -> None:
    registry = Registry(tmp_path)
    alice, alice_token = registry.join(lambda n: 100 + n, 3)
    bob, bob_token = registry.join(lambda n: 100 + n, 3, {"PROLIFIC_PID": "pp1"})
    assert (alice.id, bob.id, alice.seed) == ("p0001", "p0002", 101)
    assert len(alice_token) >= 32 and alice_token not in (tmp_path / "participants.json").read_text()
    assert oct((tmp_path / "participants.json").stat().st_mode & 0o777) == "0o600"
    again = Registry(tmp_path)  # read back from the file
    assert again.by_token(alice_token) == alice
    assert again.by_token(alice_token[:-1] + ("A" if alice_token[-1] != "A" else "B")) is None
    assert again.by_token("../../etc/passwd") is None
    back, new_token = again.join(lambda n: 0, 3, {"PROLIFIC_PID": "pp1"})
    assert back.id == "p0002" and again.by_token(bob_token) is None and again.by_token(new_token) == back
    with pytest.raises(InvalidInputError, match="PROLIFIC_PID"):
        again.join(lambda n: 0, 3, {"PROLIFIC_PID": "../x"})
    again.join(lambda n: 0, 3)
    with pytest.raises(PreconditionError, match="full"):
        again.join(lambda n: 0, 3)
    secret = dashboard_secret(tmp_path)
    assert dashboard_secret(tmp_path) == secret and len(secret) >= 32


def test_label_checks() -> None:
    assert check_vad([1, -1, 0.5]).as_array().tolist() == [1.0, -1.0, 0.5]
    for bad in ([math.nan, 0, 0], [math.inf, 0, 0], [1.01, 0, 0], [0, 0], [True, 0, 0], "0,0,0", None):
        with pytest.raises(InvalidInputError):
            check_vad(bad)
    assert check_text("  happy ") == "happy"
    for bad in ("", "   ", "x" * 501, "a\x1bb", 3):
        with pytest.raises(InvalidInputError):
            check_text(bad)


def test_the_cli_imports_no_web_stack() -> None:
    import subprocess
    import sys

    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, vadcli.cli; web = ('starlette', 'uvicorn', 'jinja2', 'httpx'); "
            "print(sorted(m for m in web if m in sys.modules))",
        ],
        capture_output=True,
        text=True,
    )
    assert probe.stdout.strip() == "[]", probe.stderr


def _die_once(marker: str) -> dict[str, object]:
    """A job whose process is killed the first time it runs (as the kernel kills one out of memory)."""
    import os

    path = Path(marker)
    if not path.exists():
        path.write_text("killed once")
        os._exit(9)
    return {"pid": os.getpid()}


@pytest.mark.slow
def test_a_killed_pool_process_is_replaced_and_its_job_run_again(tmp_path: Path) -> None:
    import threading

    from vadcli.study.worker import Worker

    worker = Worker(1)
    ended = threading.Event()
    outcome: dict[str, object] = {}

    def done(key: str, result: object, error: object) -> None:
        outcome.update(key=key, result=result, error=error)
        ended.set()

    try:
        assert worker.submit("p0001:round-2", _die_once, str(tmp_path / "marker"), on_done=done)
        assert ended.wait(240)
        assert outcome["error"] is None and isinstance(outcome["result"], dict)
        assert worker.restarts == 1 and worker.pending() == 0
        assert [job["key"] for job in worker.finished] == ["p0001:round-2"]
    finally:
        worker.close()
