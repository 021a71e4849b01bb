"""The control API (FastAPI): status, streams, calibration, tuning, source, policy, recording.

Every mutating endpoint enqueues a command for the loop and waits for its answer: 200 with the new
state, or 4xx with a message that says why nothing changed. The API never touches the simulation.

With a token (the server is exposed beyond loopback, or one was given), every request needs
exactly `Authorization: Bearer <token>`, the documentation routes (`/docs`, `/redoc`,
`/openapi.json`) and unknown paths included: anything else is answered 401 before the body is
read. A token in the query string is not looked at.

Size limits (the constants below; a request over one changes nothing):

- a request body over `MAX_BODY_BYTES` (64 KiB) is refused with 413, from its Content-Length
  before anything is read, or while it is read (chunked bodies), before it is parsed;
- names (calibration and operator names) longer than `MAX_NAME_CHARS` (64), a recording's task
  text longer than `MAX_TASK_CHARS` (1000), a source or policy longer than
  `MAX_SPEC_CHARS` (a 4096-character path plus its `replay:` / `checkpoint:` prefix), a motion
  longer than `MAX_MOTION_CHARS` (64), non-finite numbers and unknown fields are refused with
  422 by the request models;
- names must match `[A-Za-z0-9][A-Za-z0-9_.-]*` in full (no trailing newline, slash, `..` or
  NUL): checked by the calibration store, 422.
"""

from __future__ import annotations

import hmac
import json
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

import numpy as np
from fastapi import FastAPI, HTTPException
from fastapi import Path as PathParam
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from policies.policy_registry import registered_policies
from recordings.recorder import MAX_TASK_CHARS
from server.errors import CommandRejected
from server.loop import commands as cmd
from server.operators.source_registry import registered_sources
from server.operators.synthetic_operator import MOTIONS
from sim.scenes import SCENES, THROW_SPEED_RANGE

API_VERSION = "1"

# Size limits of everything a client sends (documented in the module docstring and the README).
MAX_BODY_BYTES = 64 * 1024
"""Largest request body [bytes]; larger ones are answered 413 unread."""
MAX_NAME_CHARS = 64
"""Longest calibration or operator name [characters] (the calibration store's pattern)."""
MAX_PATH_CHARS = 4096
"""Longest file path inside a source or policy (`replay:FILE`, `checkpoint:PATH`) [characters]."""
MAX_SPEC_CHARS = MAX_PATH_CHARS + 32
"""Longest source or policy string [characters]: a registered name, ':' and a path."""
MAX_MOTION_CHARS = 64
"""Longest motion name [characters]."""
__all__ = ["API_VERSION", "MAX_BODY_BYTES", "MAX_MOTION_CHARS", "MAX_NAME_CHARS",
           "MAX_PATH_CHARS", "MAX_SPEC_CHARS", "MAX_TASK_CHARS", "create_app"]


class _Request(BaseModel):
    # Unknown fields (a typo such as "omega") and NaN/inf are refused rather than ignored, so a
    # 200 always means the command did what its body says.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class TuningRequest(_Request):
    omega_n: float | None = Field(None, description="natural frequency [rad/s]")
    zeta: float | None = Field(None, description="damping ratio")
    eta: float | None = Field(None, description="feedforward ratio for arms, legs and waist")
    eta_arms: float | None = None
    eta_legs: float | None = None
    eta_waist: float | None = None
    eta_indirect: float | None = Field(None, description="ankles, waist roll/pitch (default 0)")


class NameRequest(_Request):
    name: str = Field(min_length=1, max_length=MAX_NAME_CHARS, description="calibration name")


class CalibrateRequest(_Request):
    # "" is refused, not read as "no name": a client that meant to save would not notice.
    operator: str | None = Field(None, min_length=1, max_length=MAX_NAME_CHARS,
                                 description="save the calibration under this name too")


class SourceRequest(_Request):
    source: str = Field(max_length=MAX_SPEC_CHARS, description="a source id or `replay:FILE`")


class PolicyRequest(_Request):
    policy: str = Field(max_length=MAX_SPEC_CHARS, description="a policy or `checkpoint:PATH`")


class SceneRequest(_Request):
    scene: str = Field(max_length=MAX_NAME_CHARS, description="a scene: " + ", ".join(SCENES))
    throw_speed_mps: float | None = Field(None, description="the `catch` scene's throw speed "
                                          "[m/s]; the server refuses one outside "
                                          f"{THROW_SPEED_RANGE[0]:g}-{THROW_SPEED_RANGE[1]:g}")


class SceneResetRequest(_Request):
    throw_speed_mps: float | None = Field(None, description="as in SceneRequest")


class MotionRequest(_Request):
    motion: str = Field(max_length=MAX_MOTION_CHARS)


class ResumeRequest(_Request):
    confirm: bool = Field(False, description="engage even when the operator's mapped hands are "
                          "far from the robot's (the loop's engage_gate_m)")


class RecordingRequest(_Request):
    task: str = Field("", max_length=MAX_TASK_CHARS, description="what the episode shows")


class _RequestGuard:
    """ASGI middleware in front of every route (the documentation routes and unknown paths too):
    the bearer token first, then the body size, before any route or parser sees the request.

    The body is read here, at most `max_body_bytes` of it, and handed on whole; a larger one is
    answered 413 (uvicorn discards the rest of it, so the client still reads the answer).
    """

    def __init__(self, app, *, token: str | None, max_body_bytes: int):
        self.app = app
        self.expected = None if token is None else f"Bearer {token}".encode()
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = scope.get("headers") or []
        if self.expected is not None:
            given = [value for key, value in headers if key.lower() == b"authorization"]
            # One header, byte for byte; compare_digest so the time does not tell the prefix.
            if len(given) != 1 or not hmac.compare_digest(given[0], self.expected):
                await _answer(send, 401, "missing or wrong bearer token",
                              [(b"www-authenticate", b"Bearer")])
                return
        declared = [value for key, value in headers if key.lower() == b"content-length"]
        if declared:
            try:
                length = int(declared[0])
            except ValueError:
                await _answer(send, 400, "Content-Length is not a number")
                return
            if length > self.max_body_bytes:
                await _answer(send, 413, self._too_large())
                return
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                await _answer(send, 413, self._too_large())
                return
            chunks.append(chunk)
            more = message.get("more_body", False)
        body, replayed = b"".join(chunks), False

        async def replay():
            nonlocal replayed
            if replayed:
                return await receive()  # after the body: wait for a disconnect, as before
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)

    def _too_large(self) -> str:
        return f"request body too large: at most {self.max_body_bytes} bytes"


async def _answer(send, status: int, detail: str, headers=()) -> None:
    payload = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode()), *headers]})
    await send({"type": "http.response.body", "body": payload})


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def create_app(loop, token: str | None = None, command_timeout_s: float = 5.0,
               recordings=None) -> FastAPI:
    """The FastAPI app over a running TeleopLoop.

    Args:
        loop: The loop (its thread must be ticking for commands to be answered).
        token: Required bearer token on every path, the documentation routes included, or
            None on loopback.
        command_timeout_s: How long a request waits for the loop to apply its command.
        recordings: The episode store, for listing episodes (None: no recording support).
    """
    app = FastAPI(title="ExtremControl console API", version=API_VERSION,
                  description="Control the simulated G1 teleoperation server.")

    # The token and the body size are checked by the middleware, for every path.
    app.add_middleware(_RequestGuard, token=token, max_body_bytes=MAX_BODY_BYTES)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own handler echoes the input, and a NaN or inf in it cannot be written as
        # JSON: the answer would be a 500. Non-finite numbers are answered as null.
        return JSONResponse(status_code=422,
                            content={"detail": _jsonable(jsonable_encoder(exc.errors()))})

    def run(command: cmd.Command) -> Any:
        future = loop.submit(command)
        try:
            return _jsonable(future.result(timeout=command_timeout_s))
        except CommandRejected as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
        except FutureTimeout:
            future.cancel()
            raise HTTPException(status_code=503,
                                detail="the loop did not answer in time: is it running?") from None

    @app.get("/api/status")
    def status() -> dict:
        snap = loop.snapshot
        return _jsonable({"time_s": snap.time_s, "tick": snap.tick, "safety": snap.safety,
                          "safety_reason": snap.safety_reason, **snap.status})

    @app.get("/api/registry")
    def registry() -> dict:
        """What this server can run: the policy and source registries and the motions."""
        return {"policies": [{"name": s.name, "usage": s.usage, "summary": s.summary,
                              "argument": s.argument, "base_mode": s.base_mode}
                             for s in registered_policies()],
                "sources": [{"name": s.name, "usage": s.usage, "summary": s.summary,
                             "argument": s.argument} for s in registered_sources()],
                "seen_sources": loop.known_sources(),
                "motions": list(MOTIONS),
                "scenes": [{"name": s.name, "summary": s.summary, "objects": list(s.objects)}
                           for s in SCENES.values()]}

    @app.get("/api/streams")
    def streams() -> dict:
        health = {name: vars(h) if hasattr(h, "__dict__") else h._asdict()
                  for name, h in loop.store.health().items()}
        return _jsonable({"active": loop.source, "streams": health,
                          "rejected": loop.store.rejected()})

    @app.get("/api/metrics")
    def metrics() -> dict:
        return _jsonable({"stage_latency_ms": loop.timing.summary(last=3000),
                          "latency": loop.snapshot.status.get("latency"),
                          "tracking": loop.tracking_means(recent=True),
                          "deadline_misses": loop.deadline_misses, "stalls": loop.stalls,
                          "rtf": loop.snapshot.status.get("rtf")})

    @app.get("/api/state")
    def state() -> dict:
        snap = loop.snapshot
        return _jsonable({"time_s": snap.time_s, "q": snap.q, "q_target": snap.q_target,
                          "joint_names": list(loop.sim.joint_names),
                          "link_positions": snap.link_positions,
                          "target_positions": snap.target_positions})

    @app.post("/api/calibrate")
    def calibrate_now(body: CalibrateRequest | None = None) -> dict:
        return run(cmd.Calibrate(operator=body.operator if body else None))

    @app.get("/api/calibrations")
    def calibrations() -> dict:
        store = loop.calibrations
        return {"names": store.names() if store is not None else []}

    @app.post("/api/calibrations")
    def save_calibration(body: NameRequest) -> dict:
        return run(cmd.SaveCalibration(body.name))

    @app.post("/api/calibrations/{name}/load")
    def load_calibration(name: str = PathParam(max_length=MAX_NAME_CHARS)) -> dict:
        return run(cmd.LoadCalibration(name))

    @app.get("/api/tuning")
    def get_tuning() -> dict:
        return _jsonable(loop.tuning.as_dict())

    @app.post("/api/tuning")
    def set_tuning(body: TuningRequest) -> dict:
        return run(cmd.SetTuning(**body.model_dump()))

    @app.post("/api/source")
    def set_source(body: SourceRequest) -> dict:
        return run(cmd.SetSource(body.source))

    @app.post("/api/policy")
    def set_policy(body: PolicyRequest) -> dict:
        return run(cmd.SetPolicy(body.policy))

    @app.get("/api/scene")
    def get_scene() -> dict:
        return _jsonable(loop.snapshot.status.get("scene"))

    @app.post("/api/scene")
    def set_scene(body: SceneRequest) -> dict:
        return run(cmd.SetScene(body.scene, body.throw_speed_mps))

    @app.post("/api/scene/reset")
    def reset_scene(body: SceneResetRequest | None = None) -> dict:
        return run(cmd.ResetScene(body.throw_speed_mps if body else None))

    @app.post("/api/motion")
    def set_motion(body: MotionRequest) -> dict:
        return run(cmd.SetMotion(body.motion))

    @app.post("/api/resume")
    def resume(body: ResumeRequest | None = None) -> dict:
        return run(cmd.Resume(confirm=body.confirm if body else False))

    for action in ("start", "stop", "discard"):
        def recording(body: RecordingRequest | None = None, _action: str = action) -> dict:
            return run(cmd.Recording(_action, task=body.task if body else ""))

        app.post(f"/api/recording/{action}", name=f"recording_{action}")(recording)

    @app.get("/api/episodes")
    def episodes() -> dict:
        if recordings is None:
            return {"episodes": []}
        return _jsonable({"episodes": recordings.list_episodes()})

    return app
