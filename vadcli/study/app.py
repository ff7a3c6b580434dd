"""The study's web app (Starlette): the participant's pages and API, the researcher's dashboard.

Security model (docs/study.md says the same to users):

* A participant's link holds their token in the path (``/p/TOKEN``): 192 random bits, looked up by its
  SHA-256 and compared in constant time; an unknown token is 404. A page and its API reach only that
  participant's state; nothing from a request ever names a file (motions are looked up by a 16-hex-digit
  uid among the participant's own trajectories).
* Every POST needs the participant's CSRF token (HMAC of their id under the study's secret, given in
  their page) in the ``X-Study-Csrf`` header, an ``Origin`` (or ``Referer``) of this server, and a JSON
  body of at most ``MAX_BODY`` bytes; anything else is refused (403, 415, 413, 400).
* The dashboard is ``/dashboard/SECRET`` (the secret printed at start, kept in ``dashboard.secret``,
  mode 0600); a wrong or missing secret is 403.
* Pages send ``Referrer-Policy: no-referrer`` (the token never leaks to another site), a strict
  Content-Security-Policy (scripts and styles from this server only) and ``Cache-Control: no-store``.
* The server binds 127.0.0.1 unless told otherwise; requests whose ``Host`` is not this server's are
  refused (DNS rebinding).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import json
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from vadcli.errors import InvalidInputError, OutputError, PreconditionError, VadError
from vadcli.study import metrics
from vadcli.study.engine import ITEM_PATTERN, Study
from vadcli.study.motion import MOTION_COLUMNS, MOTION_FPS, MOTION_SIZE, cached_path, render_to_cache
from vadcli.study.store import PROLIFIC_KEYS, Participant, dashboard_secret

MAX_BODY = 16 * 1024
WAIT_S = 20.0
"""The longest ``GET /p/TOKEN/state?wait=1`` holds a waiting participant's request open: it answers as
soon as their next round is ready (the page asks again after a timeout)."""
UID_PATTERN = ITEM_PATTERN
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
)
PACKAGE = Path(__file__).resolve().parent


def create_app(study: Study, *, allowed_hosts: tuple[str, ...] | None = None) -> Any:
    """The ASGI app of ``study``. ``allowed_hosts``: Host names accepted (None: any)."""
    from jinja2 import Environment, FileSystemLoader, select_autoescape
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    templates = Environment(
        loader=FileSystemLoader(str(PACKAGE / "templates")), autoescape=select_autoescape(["html"])
    )
    secret = dashboard_secret(study.folder)
    config = study.config
    loop: list[asyncio.AbstractEventLoop] = []
    ready: dict[str, asyncio.Event] = {}
    """Per participant, set when their background work ends (only touched in the event loop)."""

    def wake(participant_id: str) -> None:
        event = ready.pop(participant_id, None)
        if event is not None:
            event.set()

    def changed(participant_id: str) -> None:  # a background thread
        if loop:
            loop[0].call_soon_threadsafe(wake, participant_id)

    study.on_change(changed)

    def csrf_token(participant: Participant) -> str:
        return hmac.new(secret.encode(), f"csrf:{participant.id}".encode(), hashlib.sha256).hexdigest()

    def headers(extra: dict[str, str] | None = None) -> dict[str, str]:
        return {
            "Referrer-Policy": "no-referrer",
            "X-Content-Type-Options": "nosniff",
            "Content-Security-Policy": CSP,
            "Cache-Control": "no-store",
            **(extra or {}),
        }

    def refuse(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status, headers=headers())

    def host_ok(request: Request) -> bool:
        if allowed_hosts is None:
            return True
        host = request.headers.get("host", "")
        name = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
        return name in allowed_hosts

    def participant_of(request: Request) -> Participant | None:
        token = request.path_params.get("token", "")
        return study.registry.by_token(token) if isinstance(token, str) else None

    def same_origin(request: Request) -> bool:
        origin = request.headers.get("origin") or request.headers.get("referer") or ""
        if not origin:
            return False
        parts = urlsplit(origin)
        own = request.headers.get("host", "")
        return parts.scheme in ("http", "https") and parts.netloc == own and bool(own)

    async def body_of(request: Request, participant: Participant) -> dict[str, Any] | JSONResponse:
        """The checked JSON body of a participant's POST, or the refusal."""
        if not same_origin(request):
            return refuse(403, "cross-site request refused (Origin is not this server)")
        given = request.headers.get("x-study-csrf", "")
        if not hmac.compare_digest(given.encode(), csrf_token(participant).encode()):
            return refuse(403, "missing or wrong X-Study-Csrf header")
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return refuse(415, "send JSON (Content-Type: application/json)")
        declared = request.headers.get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > MAX_BODY):
            return refuse(413, f"the body is larger than {MAX_BODY} bytes")
        raw = b""
        async for chunk in request.stream():
            raw += chunk
            if len(raw) > MAX_BODY:
                return refuse(413, f"the body is larger than {MAX_BODY} bytes")
        try:
            data = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError):
            return refuse(400, "the body is not valid JSON")
        if not isinstance(data, dict):
            return refuse(400, "the body must be a JSON object")
        return data

    def guarded(
        handler: Callable[[Request], Awaitable[Response]],
    ) -> Callable[[Request], Awaitable[Response]]:
        async def wrapped(request: Request) -> Response:
            if not host_ok(request):
                return refuse(400, "unknown Host")
            try:
                return await handler(request)
            except InvalidInputError as error:
                return refuse(400, str(error))
            except PreconditionError as error:
                return refuse(409, str(error))
            except OutputError as error:
                return refuse(503, f"your answer could not be saved ({error}); it was not stored")
            except VadError as error:
                return refuse(500, str(error))

        return wrapped

    # ------------------------------------------------------------------------------ participants
    async def home(request: Request) -> Response:
        page = templates.get_template("home.html").render(title=config.title)
        return HTMLResponse(page, headers=headers())

    async def join(request: Request) -> Response:
        prolific = {key: request.query_params[key] for key in PROLIFIC_KEYS if key in request.query_params}
        _participant, token = await run_in_threadpool(study.join, prolific)
        return RedirectResponse(f"/p/{token}", status_code=303, headers=headers())

    async def page(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return refuse(404, "no such participant link")
        html = templates.get_template("participant.html").render(
            title=config.title,
            csrf=csrf_token(participant),
            consent=config.consent,
            instructions=config.instructions,
            label_mode=config.label_mode,
            participant=participant.id,
        )
        return HTMLResponse(html, headers=headers())

    async def state(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return refuse(404, "no such participant link")
        found = await run_in_threadpool(study.stage, participant.id)
        if found.get("stage") == "waiting" and request.query_params.get("wait") == "1":
            # Long poll: answer when the round is ready (or after WAIT_S), not every half second.
            if not loop:
                loop.append(asyncio.get_running_loop())
            event = ready.setdefault(participant.id, asyncio.Event())
            found = await run_in_threadpool(study.stage, participant.id)  # it may have ended meanwhile
            if found.get("stage") == "waiting":
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(event.wait(), WAIT_S)
                found = await run_in_threadpool(study.stage, participant.id)
        return JSONResponse(found, headers=headers())

    def post(
        action: Callable[[Participant, dict[str, Any]], Any],
    ) -> Callable[[Request], Awaitable[Response]]:
        async def endpoint(request: Request) -> Response:
            participant = participant_of(request)
            if participant is None:
                return refuse(404, "no such participant link")
            data = await body_of(request, participant)
            if isinstance(data, JSONResponse):
                return data
            result = await run_in_threadpool(action, participant, data)
            return JSONResponse(result, headers=headers())

        return endpoint

    def do_consent(participant: Participant, data: dict[str, Any]) -> Any:
        if data.get("agree") is not True:
            raise InvalidInputError("agree: consent needs agree = true")
        return study.consent(participant.id)

    def do_practice(participant: Participant, data: dict[str, Any]) -> Any:
        return study.practiced(participant.id)

    def do_text(participant: Participant, data: dict[str, Any]) -> Any:
        vad, backend = study.text_to_vad(data.get("text"))
        return {"vad": [float(v) for v in vad.as_array()], "backend": backend}

    def do_label(participant: Participant, data: dict[str, Any]) -> Any:
        item = data.get("item")
        if not isinstance(item, str):
            raise InvalidInputError("item: missing")
        text = data.get("text") or ""
        if text and config.label_mode == "sliders":
            raise InvalidInputError("text: this study takes sliders only")
        if not text and config.label_mode == "words":
            raise InvalidInputError("text: this study takes words or sentences")
        stored, label = study.label(participant.id, item, data.get("vad"), text)
        return {
            "stored": stored,
            "label": {
                "vad": [float(v) for v in label.vad.as_array()],
                "source": label.source,
                "text": label.text,
            },
            "state": study.stage(participant.id),
        }

    def do_answer(participant: Participant, data: dict[str, Any]) -> Any:
        stored, answer = study.answer(
            participant.id, data.get("key"), data.get("rating"), data.get("picked"), data.get("seconds")
        )
        return {
            "stored": stored,
            "answer": {"key": answer.key, "rating": answer.rating, "ranking": list(answer.ranking)},
            "state": study.stage(participant.id),
        }

    def motion_json(participant: Participant, uid: str) -> Any:
        found = _motion(participant, uid)
        from vadcli.registry import entry_for
        from vadcli.render.common import frame_times
        from vadcli.study.page_scene import page_scene

        count = len(frame_times(found.trajectory, MOTION_FPS))
        entry = _renderer(found)
        # Where the page draws this robot itself, the scene it draws from (no PNG is asked for).
        scene = page_scene(entry_for(config.robot).renderer, found.trajectory)
        return {
            "uid": uid,
            "drawn": entry is not None,
            "scene": scene,
            "frames": count,
            "columns": MOTION_COLUMNS,
            "width": MOTION_SIZE[0],
            "height": MOTION_SIZE[1],
            "fps": MOTION_FPS,
            "duration": float(found.trajectory.duration_s),
        }

    def _motion(participant: Participant, uid: str) -> Any:
        if not UID_PATTERN.match(uid) or uid.endswith("-repeat"):
            raise InvalidInputError("motion: not a motion id")
        found = study.find_trajectory(study.state(participant.id), uid)
        if found is None:
            raise InvalidInputError("motion: not one of your motions")
        return found

    def _renderer(found: Any) -> Any:
        from vadcli.registry import entry_for

        return entry_for(config.robot).renderer_module()

    def motion_png(participant: Participant, uid: str) -> bytes:
        found = _motion(participant, uid)
        path = cached_path(study.folder, uid)  # uid checked above: 16 hex digits
        with contextlib.suppress(FileNotFoundError):
            return path.read_bytes()  # drawn ahead by the background pool, or asked for before
        renderer = _renderer(found)
        if renderer is None:
            raise PreconditionError("this robot has no animation")
        return render_to_cache(study.folder, renderer, uid, found.trajectory)

    async def motion(request: Request) -> Response:
        participant = participant_of(request)
        if participant is None:
            return refuse(404, "no such participant link")
        name = str(request.path_params["name"])
        if name.endswith(".json"):
            found = await run_in_threadpool(motion_json, participant, name[: -len(".json")])
            return JSONResponse(found, headers=headers())
        if name.endswith(".png"):
            data = await run_in_threadpool(motion_png, participant, name[: -len(".png")])
            return Response(
                data, media_type="image/png", headers=headers({"Cache-Control": "private, max-age=3600"})
            )
        return refuse(404, "no such motion")

    # ------------------------------------------------------------------------------ dashboard
    def dashboard_ok(request: Request) -> bool:
        given = str(request.path_params.get("secret", ""))
        return hmac.compare_digest(given.encode(), secret.encode())

    async def dashboard(request: Request) -> Response:
        if not dashboard_ok(request):
            return refuse(403, "wrong dashboard secret")
        data = await run_in_threadpool(metrics.overview, study)
        html = templates.get_template("dashboard.html").render(title=config.title, data=data, config=config)
        return HTMLResponse(html, headers=headers())

    async def dashboard_data(request: Request) -> Response:
        if not dashboard_ok(request):
            return refuse(403, "wrong dashboard secret")
        data = await run_in_threadpool(metrics.overview, study)
        return JSONResponse(data, headers=headers())

    async def no_dashboard(request: Request) -> Response:
        return refuse(403, "the dashboard needs its secret: /dashboard/SECRET")

    routes = [
        Route("/", guarded(home)),
        Route("/join", guarded(join)),
        Route("/p/{token}", guarded(page)),
        Route("/p/{token}/state", guarded(state)),
        Route("/p/{token}/consent", guarded(post(do_consent)), methods=["POST"]),
        Route("/p/{token}/practice", guarded(post(do_practice)), methods=["POST"]),
        Route("/p/{token}/text", guarded(post(do_text)), methods=["POST"]),
        Route("/p/{token}/label", guarded(post(do_label)), methods=["POST"]),
        Route("/p/{token}/answer", guarded(post(do_answer)), methods=["POST"]),
        Route("/p/{token}/motion/{name}", guarded(motion)),
        Route("/dashboard", guarded(no_dashboard)),
        Route("/dashboard/{secret}", guarded(dashboard)),
        Route("/dashboard/{secret}/data.json", guarded(dashboard_data)),
        Mount("/static", app=StaticFiles(directory=str(PACKAGE / "static")), name="static"),
    ]
    return Starlette(routes=routes)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number")
