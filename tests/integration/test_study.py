"""``vad study``: the participant's whole way through the Starlette app (TestClient), its security, the
dashboard's metrics against ``vad evaluate`` on the same files, and export."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest

from tests.helpers import vad
from vadcli.labeller.language import WordLexiconTextToVad
from vadcli.session.io import read_session
from vadcli.study import config as study_config
from vadcli.study.app import create_app
from vadcli.study.engine import Study

FAST = dict(
    rounds=2, queries_per_round=2, attention_checks=1, evaluation_emotions=2, evaluation_tasks=1,
    base_iterations=10, style_iterations=10, train_iterations=50, workers=0, strategy="active",
    completion_code="C0DE42", seed=3,
)  # fmt: skip
ORIGIN = "http://testserver"


def make_study(folder: Path, **changes: Any) -> Study:
    study_config.write(folder, study_config.StudyConfig(**{**FAST, **changes}))
    study = Study(folder, text_to_vad=WordLexiconTextToVad())
    study.prepare_common()
    return study


@pytest.fixture
def client(tmp_path: Path) -> Any:
    from starlette.testclient import TestClient

    study = make_study(tmp_path / "study")
    with TestClient(create_app(study), follow_redirects=False) as test_client:
        test_client.study = study  # type: ignore[attr-defined]
        yield test_client
    study.close()


class Participant:
    """One participant driving the API as the page's script does."""

    def __init__(self, client: Any, query: str = "") -> None:
        self.client = client
        joined = client.get("/join" + query)
        assert joined.status_code == 303
        self.base = joined.headers["location"]
        page = client.get(self.base)
        assert page.status_code == 200
        self.csrf = page.text.split('data-csrf="', 1)[1].split('"', 1)[0]

    def post(self, path: str, body: Any, **headers: str) -> Any:
        sent = {"Content-Type": "application/json", "X-Study-Csrf": self.csrf, "Origin": ORIGIN, **headers}
        return self.client.post(self.base + path, content=json.dumps(body), headers=sent)

    def state(self, wait: float = 60.0) -> dict[str, Any]:
        deadline = time.monotonic() + wait
        while True:
            found = self.client.get(self.base + "/state").json()
            if found["stage"] != "waiting" or time.monotonic() > deadline:
                return found  # type: ignore[no-any-return]
            time.sleep(0.05)


def simulated_vad(study: Study, state: Any, item: str) -> list[float]:
    found = study.find_trajectory(state, item.replace("-repeat", ""))
    assert found is not None
    from vadcli.registry import load_robot

    return [float(v) for v in load_robot("vacuumbot").perceive(found.trajectory).as_array()]


def finish(client: Any, person: Participant, *, text_first: bool = False) -> dict[str, Any]:
    study: Study = client.study
    assert person.post("/consent", {"agree": True}).json()["stage"] == "instructions"
    assert person.post("/practice", {}).json()["stage"] in ("label", "waiting")
    participant_id = study.registry.all()[-1].id
    given = 0
    while True:
        state = person.state()
        if state["stage"] != "label":
            break
        if text_first and given == 0:
            reply = person.post("/label", {"item": state["item"], "text": "happy"})
            assert reply.json()["label"]["source"] == "language"
        else:
            vad_values = simulated_vad(study, study.state(participant_id), state["item"])
            reply = person.post("/label", {"item": state["item"], "vad": vad_values})
        assert reply.status_code == 200, reply.text
        assert reply.json()["stored"] is True
        given += 1
    assert state["stage"] == "evaluate", state
    while state["stage"] == "evaluate":
        question = state["question"]
        if question["kind"] == "likert":
            body = {"key": question["key"], "rating": 6}
        else:
            body = {"key": question["key"], "picked": question["emotions"][: question["picks"]]}
        reply = person.post("/answer", body)
        assert reply.status_code == 200, reply.text
        state = reply.json()["state"]
    assert state["stage"] == "done"
    return {"labels": given, "state": state, "id": participant_id}


@pytest.mark.slow
def test_one_participant_from_consent_to_completion_and_vad_evaluate_agrees(
    client: Any, tmp_path: Path
) -> None:
    study: Study = client.study
    person = Participant(client, "?PROLIFIC_PID=abc123&STUDY_ID=s1&SESSION_ID=x9")
    done = finish(client, person, text_first=True)
    # 2 rounds of 2 queries, the attention check shown twice
    assert done["labels"] == 2 + 2 + 1 + 1
    assert done["state"]["completion_code"] == "C0DE42"
    assert done["state"]["redirect"] == "https://app.prolific.com/submissions/complete?cc=C0DE42"
    home = tmp_path / "study" / "participants" / done["id"]
    session = read_session(home / "session.h5")
    assert len(session.labels) == 6
    assert {label.labeller for label in session.labels} == {done["id"]}
    assert {label.source for label in session.labels} == {"human", "language"}
    assert [label.text for label in session.labels if label.source == "language"] == ["happy"]
    check = study.attention_items()[0].uid
    assert sum(label.trajectory == check for label in session.labels) == 2
    assert session.history[-1]["options"]["prolific"]["PROLIFIC_PID"] == "abc123"
    # the study's metrics are `vad evaluate`'s on the participant's own files
    dashboard = study.state(done["id"]).metrics
    assert dashboard is not None
    seed = study.registry.get(done["id"]).seed
    result = vad(
        "evaluate", "--model", str(home / "model-2.h5"), "-N", "2", "-M", "1", "--seed", str(seed),
        "--evaluator", "human", "--plain", "--answers", str(home / "answers.jsonl"),
        "--base-iterations", "10", "--style-iterations", "10", "-o", str(tmp_path / "eval.h5"), "--json",
        stdin=b"",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr.decode()
    printed = json.loads(result.stdout)
    assert printed["overall"]["quality"] == pytest.approx(dashboard["overall"]["quality"])
    assert printed["overall"]["top1"] == dashboard["overall"]["top1"]
    assert printed["overall"]["top2"] == dashboard["overall"]["top2"]
    assert dashboard["overall"]["likert_count"] == 2


def test_double_submit_stores_one_label_and_resume_after_restart(client: Any, tmp_path: Path) -> None:
    study: Study = client.study
    person = Participant(client)
    person.post("/consent", {"agree": True})
    person.post("/practice", {})
    state = person.state()
    assert state["stage"] == "label"
    body = {"item": state["item"], "vad": [0.5, -0.25, 0.0]}
    first = person.post("/label", body)
    second = person.post("/label", {**body, "vad": [-0.9, 0.9, 0.9]})  # another tab, other numbers
    assert first.json()["stored"] is True and second.json()["stored"] is False
    assert second.json()["label"]["vad"] == [0.5, -0.25, 0.0]
    participant_id = study.registry.all()[0].id
    session = read_session(tmp_path / "study" / "participants" / participant_id / "session.h5")
    assert [list(label.vad.as_array()) for label in session.labels] == [[0.5, -0.25, 0.0]]
    # a fresh server on the same folder: the same link resumes at the next motion
    from starlette.testclient import TestClient

    again = Study(tmp_path / "study")
    with TestClient(create_app(again)) as fresh:
        resumed = fresh.get(person.base + "/state").json()
    again.close()
    assert resumed["stage"] == "label" and resumed["item"] != state["item"]
    assert resumed["position"] == 2


def test_security_refusals(client: Any) -> None:
    alice, bob = Participant(client), Participant(client)
    alice.post("/consent", {"agree": True})
    assert alice.post("/practice", {}).status_code == 200
    state = alice.state()
    item = state["item"]
    # bob's CSRF token on alice's link; a forged cross-site POST; no header at all
    forged = client.post(
        alice.base + "/label", content=json.dumps({"item": item, "vad": [0, 0, 0]}),
        headers={"Content-Type": "application/json", "X-Study-Csrf": bob.csrf, "Origin": ORIGIN},
    )  # fmt: skip
    assert forged.status_code == 403
    assert (
        alice.post("/label", {"item": item, "vad": [0, 0, 0]}, Origin="https://evil.example").status_code
        == 403
    )
    bare = client.post(alice.base + "/label", content="{}", headers={"Content-Type": "application/json"})
    assert bare.status_code == 403
    # bob cannot label alice's motion nor see it
    assert bob.post("/label", {"item": item, "vad": [0, 0, 0]}).status_code in (400, 409)
    study: Study = client.study
    alice_state = study.state(study.registry.all()[0].id)
    assert alice_state.rounds[0] is not None
    own = alice_state.rounds[0].trajectories[0].uid  # one of alice's queries, not a motion everyone sees
    assert client.get(alice.base + f"/motion/{own}.json").status_code == 200
    assert client.get(bob.base + f"/motion/{own}.json").status_code == 400
    assert client.get(bob.base + f"/motion/{own}.png").status_code == 400
    # unknown tokens, path-like ids
    assert client.get("/p/" + "A" * 32 + "/state").status_code == 404
    assert client.get("/p/..%2F..%2Fetc/state").status_code == 404
    assert client.get(alice.base + "/motion/..%2Fstudy.toml.png").status_code in (400, 404)
    assert alice.post("/label", {"item": "../x", "vad": [0, 0, 0]}).status_code == 400
    # malformed, oversized, NaN and out-of-range VADs
    assert (
        client.post(
            alice.base + "/label",
            content="{not json",
            headers={"Content-Type": "application/json", "X-Study-Csrf": alice.csrf, "Origin": ORIGIN},
        ).status_code
        == 400
    )
    assert alice.post("/label", {"item": item, "pad": "x" * 20000}).status_code == 413
    nan = client.post(
        alice.base + "/label",
        content='{"item": "' + item + '", "vad": [NaN, 0, 0]}',
        headers={"Content-Type": "application/json", "X-Study-Csrf": alice.csrf, "Origin": ORIGIN},
    )
    assert nan.status_code == 400
    assert alice.post("/label", {"item": item, "vad": [1.5, 0, 0]}).status_code == 400
    assert alice.post("/label", {"item": item, "vad": [0, 0]}).status_code == 400
    assert alice.post("/label", {"item": item, "vad": ["0", 0, 0]}).status_code == 400
    assert alice.post("/label", [1, 2]).status_code == 400
    assert alice.post("/consent", {"agree": True}, **{"Content-Type": "text/plain"}).status_code == 415
    # nothing of the refused requests was stored
    assert study.state(study.registry.all()[0].id).labels == []
    # the dashboard needs its secret
    assert client.get("/dashboard").status_code == 403
    assert client.get("/dashboard/" + "x" * 32).status_code == 403
    secret = (study.folder / "dashboard.secret").read_text().strip()
    assert client.get(f"/dashboard/{secret}").status_code == 200
    assert client.get(f"/dashboard/{secret}/data.json").json()["counts"]["participants"] == 2
    assert oct((study.folder / "dashboard.secret").stat().st_mode & 0o777) == "0o600"


def test_dns_rebinding_host_refused(tmp_path: Path) -> None:
    from starlette.testclient import TestClient

    from vadcli.study.server import allowed_hosts

    study = make_study(tmp_path / "s", attention_checks=0)
    app = create_app(study, allowed_hosts=allowed_hosts("127.0.0.1"))
    with TestClient(app, base_url="http://127.0.0.1:8000") as local:
        assert local.get("/").status_code == 200
    with TestClient(app, base_url="http://attacker.example") as remote:
        assert remote.get("/").status_code == 400
    study.close()


@pytest.mark.slow
def test_export_and_status_while_running(client: Any, tmp_path: Path) -> None:
    done = finish(client, Participant(client))
    Participant(client)  # a second one who has only joined
    out = tmp_path / "export"
    result = vad("study", "export", str(tmp_path / "study"), "-o", str(out), "--json")
    assert result.returncode == 0, result.stderr.decode()
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "answers.csv",
        "labels.csv",
        f"{done['id']}.labels.h5",
        "participants.csv",
        "pooled.labels.h5",
    ]
    assert len(read_session(out / "pooled.labels.h5").labels) == done["labels"]
    assert (out / "labels.csv").read_text().count("\n") == 1 + done["labels"]
    assert (out / "answers.csv").read_text().count("\n") == 1 + 4  # N=2, M=1: 2 Likert + 2 choice
    status = vad("study", "status", str(tmp_path / "study"), "--json")
    rows = json.loads(status.stdout)["participants"]
    assert [r["stage"] for r in rows] == ["done", "consent"]


def test_each_label_extends_the_session_file_as_write_session_would(client: Any, tmp_path: Path) -> None:
    """The study's per-answer writer builds its file once and then only adds to it, and what it writes
    is the file ``write_session`` writes for the same session (held group by group, attribute by
    attribute)."""
    from tests.unit.test_fast_session_write import _describe
    from vadcli.session.io import write_session
    from vadcli.session.model import task_key

    study: Study = client.study
    person = Participant(client)
    person.post("/consent", {"agree": True})
    person.post("/practice", {})
    participant_id = study.registry.all()[-1].id
    home = tmp_path / "study" / "participants" / participant_id
    given: list[str] = []
    for _ in range(4):  # round 1 (2 queries and the attention check), then round 2's first motion
        state = person.state()
        assert state["stage"] == "label", state
        found = study.find_trajectory(study.state(participant_id), state["item"])
        assert found is not None
        deadline = time.monotonic() + 30  # its group is prepared just after its round is ready
        while study.prepared.get(found, task_key(found.trajectory.task)) is None:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        vad_values = simulated_vad(study, study.state(participant_id), state["item"])
        assert person.post("/label", {"item": state["item"], "vad": vad_values}).json()["stored"] is True
        given.append(state["item"])
        stored = read_session(home / "session.h5")
        assert [t.uid for t in stored.trajectories] == list(dict.fromkeys(given))  # in labelling order
        assert [label.trajectory for label in stored.labels] == given
        write_session(stored, tmp_path / "again.h5")
        assert _describe(home / "session.h5") == _describe(tmp_path / "again.h5")
    writer = study.state(participant_id).writer
    assert writer is not None and writer.rebuilt == 1  # built at the first label, only extended since
    assert writer.copied == 4  # every motion's group was prepared when its round became ready


def test_long_poll_answers_when_the_round_is_ready(client: Any) -> None:
    study: Study = client.study
    person = Participant(client)
    person.post("/consent", {"agree": True})
    after = person.post("/practice", {}).json()
    found = client.get(person.base + "/state", params={"wait": "1"}).json()
    # Whether the round was ready at once or the request waited for it, the answer is the first motion.
    assert after["stage"] in ("label", "waiting")
    assert found["stage"] == "label" and found["round"] == 1 and found["position"] == 1
    assert study.round_ready_s == [] or all(s >= 0 for s in study.round_ready_s)


def test_the_pool_draws_a_rounds_motions_before_the_page_asks(tmp_path: Path) -> None:
    from vadcli.study import worker as jobs
    from vadcli.study.motion import cached_path

    study = make_study(tmp_path / "study")
    try:
        common = study.common
        assert common is not None
        uid = common.trajectories[0].uid
        assert not cached_path(study.folder, uid).exists()
        result = jobs.render_motion(str(study.folder), "", "common.h5", uid)
        assert result["drawn"] == 1
        data = cached_path(study.folder, uid).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 1000
        assert jobs.render_motion(str(study.folder), "", "common.h5", uid)["drawn"] == 0  # kept
        from starlette.testclient import TestClient

        with TestClient(create_app(study), follow_redirects=False) as test_client:
            person = Participant(test_client)
            person.post("/consent", {"agree": True})
            served = test_client.get(person.base + f"/motion/{uid}.png")
            assert served.status_code == 200 and served.content == data  # the drawn-ahead file
    finally:
        study.close()


def test_the_motion_json_carries_the_scene_the_page_draws_vacuumbot_from(client: Any) -> None:
    import numpy as np

    from vadcli.render import vacuumbot as drawer
    from vadcli.render.common import frame_times, state_at
    from vadcli.study.motion import MOTION_FPS

    person = Participant(client)
    person.post("/consent", {"agree": True})
    study: Study = client.study
    assert study.common is not None
    stored = study.common.trajectories[0]
    meta = client.get(person.base + f"/motion/{stored.uid}.json").json()
    scene = meta["scene"]
    trajectory = stored.trajectory
    times = frame_times(trajectory, MOTION_FPS)
    assert scene["drawer"] == "vacuumbot" and meta["frames"] == len(times) == len(scene["states"])
    np.testing.assert_allclose(scene["times"], times, rtol=0, atol=1e-12)
    expected = np.array([state_at(trajectory, float(t)) for t in times])
    np.testing.assert_allclose(np.array(scene["states"]), expected, rtol=0, atol=1e-12)
    assert not np.allclose(expected[0], expected[-1])  # the states move: the check above has teeth
    np.testing.assert_allclose(scene["waypoint_states"], trajectory.states, rtol=0, atol=1e-12)
    assert scene["dust_x"] == float(trajectory.task.params["dust_x"])
    assert scene["view"] == list(drawer.view_range(trajectory))
    assert scene["colours"]["cart"] == list(drawer.CART_RGB)
    assert scene["geometry"]["wheel_radius"] == drawer.WHEEL_RADIUS
    # still checked: a motion that is not the participant's is refused with the scene
    assert client.get(person.base + "/motion/0123456789abcdef.json").status_code == 400


def test_no_png_is_drawn_ahead_for_a_robot_the_page_draws(tmp_path: Path) -> None:
    from vadcli.study.page_scene import page_draws, page_scene

    folder = tmp_path / "study"
    study_config.write(folder, study_config.StudyConfig(**{**FAST, "workers": 1}))
    study = Study(folder, processes=1)  # a pool that would draw ahead; no process starts without a job
    try:
        assert study.page_draws and not study.draw_ahead
        study._draw("study", "", "common.h5", ["0123456789abcdef"])
        assert study.worker.pending() == 0
    finally:
        study.close()
    assert not page_draws("vadcli.render.cassie") and page_scene("vadcli.render.cassie", None) is None  # type: ignore[arg-type]


def test_a_study_with_symmetries_trains_each_participants_model_with_them(tmp_path: Path) -> None:
    from starlette.testclient import TestClient

    study = make_study(tmp_path / "study", augment="mirror,shift")
    try:
        with TestClient(create_app(study), follow_redirects=False) as test_client:
            test_client.study = study  # type: ignore[attr-defined]
            done = finish(test_client, Participant(test_client))
    finally:
        study.close()
    from vadcli.session.model import merge_sessions

    home = tmp_path / "study" / "participants" / done["id"]
    # Round 1: two queries and the attention check. The final model: every label, where the attention
    # check's two answers count once if they came in the same second with the same values.
    every = len(merge_sessions([read_session(home / "session.h5")]).labelled())
    assert every in (5, 6)
    for round_index, labels in ((1, 3), (2, every)):
        model = read_session(home / f"model-{round_index}.h5").model
        assert model is not None
        assert model.training["augment"] == ["mirror", "shift"]
        assert model.training["labels"] == labels and model.training["examples"] == 6 * labels
