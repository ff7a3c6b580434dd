"""A real browser (Debian's headless Chromium through Playwright) takes one participant from consent
to completion: the page draws VacuumBot's motions on the canvas itself (from the motion's JSON, no
PNG asked for; the picture matches the server's drawer), the canvas animates, the sliders move, the
answers land in the HDF5 file, the completion page appears. ``VAD_STUDY_SCREENSHOTS=docs/figures``
keeps a screenshot of each page there."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from vadcli.labeller.language import WordLexiconTextToVad
from vadcli.session.io import read_session
from vadcli.study import config as study_config
from vadcli.study.app import create_app
from vadcli.study.engine import Study

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync",
]  # fmt: skip
FAST = dict(
    rounds=2, queries_per_round=2, attention_checks=1, evaluation_emotions=2, evaluation_tasks=1,
    base_iterations=10, style_iterations=10, train_iterations=50, workers=0, completion_code="C0DE42",
    title="How does this robot move?",
)  # fmt: skip


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture
def server(tmp_path: Path) -> Any:
    import uvicorn

    folder = tmp_path / "study"
    study_config.write(folder, study_config.StudyConfig(**FAST))  # type: ignore[arg-type]
    study = Study(folder, text_to_vad=WordLexiconTextToVad())
    study.prepare_common()
    port = _free_port()
    app = create_app(study, allowed_hosts=("127.0.0.1",))
    instance = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=instance.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not instance.started and time.monotonic() < deadline:
        time.sleep(0.05)
    yield study, f"http://127.0.0.1:{port}"
    instance.should_exit = True
    thread.join(10)
    study.close()


@pytest.mark.slow
def test_a_participant_in_a_real_browser(server: Any, tmp_path: Path) -> None:
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail("/usr/bin/chromium is missing on CI (apt-get install chromium)")
        pytest.skip("/usr/bin/chromium is not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    study, base = server
    shots = Path(os.environ.get("VAD_STUDY_SCREENSHOTS") or tmp_path / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        # bypass_csp: Playwright's own waits evaluate strings, which the pages' strict CSP forbids
        page = browser.new_page(viewport={"width": 900, "height": 900}, bypass_csp=True)
        page.set_default_timeout(120_000)
        requested: list[str] = []
        page.on("request", lambda request: requested.append(request.url))
        page.goto(base + "/join")
        page.wait_for_selector("#stage-consent:not([hidden])")
        page.screenshot(path=str(shots / "study-consent.png"), full_page=True)
        page.check("#consent-box")
        page.click("#consent-button")
        page.wait_for_selector("#stage-instructions:not([hidden])")
        page.wait_for_function("document.getElementById('motion').dataset.frame > 0")
        page.screenshot(path=str(shots / "study-instructions.png"), full_page=True)
        previous = page.evaluate("document.getElementById('motion').dataset.uid")  # the practice motion
        page.click("#submit")  # done practising
        participant = study.registry.all()[0].id
        labelled = 0
        shown = ""
        while True:
            page.wait_for_function(
                "([shown]) => !document.getElementById('stage-evaluate').hidden || "
                "(!document.getElementById('stage-label').hidden && "
                "document.getElementById('progress').textContent !== shown)",
                arg=[shown],
                timeout=120_000,
            )
            if page.is_visible("#stage-evaluate"):
                break
            shown = page.inner_text("#progress")
            page.wait_for_function(
                "([uid]) => { const c = document.getElementById('motion'); "
                "return c.dataset.uid !== uid && +c.dataset.frame >= 0; }",
                arg=[previous],
            )
            previous = page.evaluate("document.getElementById('motion').dataset.uid")
            snapshot = "(() => { const c = document.getElementById('motion'); "
            snapshot += "return [c.toDataURL(), c.dataset.frame]; })()"
            page.click("#replay")  # replays from frame 0; collect the pictures drawn during a second
            pictures, frames = set(), set()
            for _ in range(50):
                picture, frame = page.evaluate(snapshot)
                pictures.add(picture)
                frames.add(frame)
                if len(pictures) >= 3:
                    break
                page.wait_for_timeout(20)
            assert len(pictures) >= 2, frames  # the canvas animates: its pictures differ
            assert page.evaluate("document.getElementById('motion').dataset.drawer") == "page"
            if labelled == 0:
                _compare_with_the_server_frame(page, study, participant, previous, shots)
                page.fill("#text", "cheerful")
                page.press("#text", "Enter")  # Enter in the text box shows the word's VAD on the sliders
                page.wait_for_function("document.getElementById('mapped').textContent.includes('cheerful')")
                assert float(page.input_value("#slider-0")) > 0.2  # the word's valence is on the slider
                page.screenshot(path=str(shots / "study-label.png"), full_page=True)
                page.locator("#motion").click()
                page.keyboard.press("Enter")  # Enter elsewhere submits
            else:
                page.keyboard.press("1")  # focus valence and move it by keyboard
                for _ in range(30):
                    page.keyboard.press("ArrowRight")
                assert float(page.input_value("#slider-0")) == pytest.approx(0.30)
                page.click("#submit")
            labelled += 1
            deadline = time.monotonic() + 30
            while len(study.state(participant).labels) < labelled and time.monotonic() < deadline:
                time.sleep(0.05)
            assert len(study.state(participant).labels) == labelled
        page.wait_for_selector("#question:not([hidden])")
        page.screenshot(path=str(shots / "study-evaluate.png"), full_page=True)
        answered = 0
        while not page.is_visible("#stage-done"):
            if page.is_visible("#likert"):
                page.click("#likert button[data-rating='5']")
            else:
                page.click("#choices button >> nth=0")
                page.click("#choice-submit")
            answered += 1
            page.wait_for_function(
                f"document.getElementById('progress').textContent !== 'question {answered} of 4'"
            )
            assert answered <= 4
        page.wait_for_selector("#stage-done:not([hidden])")
        assert "C0DE42" in page.inner_text("#code")
        page.screenshot(path=str(shots / "study-done.png"), full_page=True)
        secret = (study.folder / "dashboard.secret").read_text().strip()
        page.set_viewport_size({"width": 1200, "height": 700})
        page.goto(f"{base}/dashboard/{secret}")
        page.screenshot(path=str(shots / "study-dashboard.png"), full_page=True)
        browser.close()
    # VacuumBot is drawn by the page from each motion's JSON: no frame sheet was ever asked for.
    motion_requests = [url for url in requested if "/motion/" in url]
    assert len([url for url in motion_requests if url.endswith(".json")]) >= 7
    assert [url for url in motion_requests if not url.endswith(".json")] == []
    session = read_session(study.folder / "participants" / participant / "session.h5")
    assert len(session.labels) == labelled == 6
    assert session.labels[0].source == "language" and session.labels[0].text == "cheerful"
    assert float(session.labels[1].vad.as_array()[0]) == pytest.approx(0.30)
    assert answered == 4
    assert all((shots / f"study-{name}.png").stat().st_size > 5000 for name in ("consent", "label", "done"))


def _compare_with_the_server_frame(page: Any, study: Study, participant: str, uid: str, shots: Path) -> None:
    """The page's last frame of motion ``uid`` looks like the server's drawing of it: the same layout
    and colours (only anti-aliasing and the band's font differ). The two are kept in ``shots``."""
    import base64
    import io

    import numpy as np
    from PIL import Image

    from vadcli.render import vacuumbot as drawer
    from vadcli.render.common import frame_times
    from vadcli.study.motion import MOTION_FPS, MOTION_SIZE

    found = study.find_trajectory(study.state(participant), uid)
    assert found is not None
    trajectory = found.trajectory
    last = len(frame_times(trajectory, MOTION_FPS)) - 1
    page.wait_for_function(f"+document.getElementById('motion').dataset.frame === {last}")
    url = page.evaluate("document.getElementById('motion').toDataURL('image/png')")
    drawn = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    server = drawer.draw_frame(trajectory, trajectory.duration_s, size=MOTION_SIZE)
    assert drawn.size == server.size == MOTION_SIZE
    pair = Image.new("RGB", (MOTION_SIZE[0], 2 * MOTION_SIZE[1] + 6), (255, 255, 255))
    pair.paste(drawn, (0, 0))  # the page's frame above the server's
    pair.paste(server, (0, MOTION_SIZE[1] + 6))
    pair.save(shots / "study-frame-page-vs-server.png")
    difference = np.abs(np.asarray(drawn, float) - np.asarray(server, float)).max(axis=2)
    band = max(16, round(MOTION_SIZE[1] * drawer.BAND_SHARE))
    scene = difference[band + 2 :]  # below the caption band, whose text is set in another font
    assert float((scene > 40).mean()) < 0.004, float((scene > 40).mean())  # the same shapes, same places
    assert float(difference.mean()) < 1.5, float(difference.mean())
