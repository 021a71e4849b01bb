"""The control API (FastAPI): status, streams, calibration, tuning, source, policy, recording.

Every mutating endpoint enqueues a command for the loop and waits for its answer: 200 with the new
state, or 4xx with a message that says why nothing changed. The API never touches the simulation.
When the server is exposed beyond loopback, every request needs `Authorization: Bearer <token>`.
"""

from __future__ import annotations

import hmac
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Request
from pydantic import BaseModel, Field

from policies.policy_registry import registered_policies
from server.errors import CommandRejected
from server.loop import commands as cmd
from server.operators.source_registry import registered_sources
from server.operators.synthetic_operator import MOTIONS

API_VERSION = "1"


class TuningRequest(BaseModel):
    omega_n: float | None = Field(None, description="natural frequency [rad/s]")
    zeta: float | None = Field(None, description="damping ratio")
    eta: float | None = Field(None, description="feedforward ratio for arms, legs and waist")
    eta_arms: float | None = None
    eta_legs: float | None = None
    eta_waist: float | None = None
    eta_indirect: float | None = Field(None, description="ankles, waist roll/pitch (default 0)")


class NameRequest(BaseModel):
    name: str


class CalibrateRequest(BaseModel):
    operator: str | None = Field(None, description="save the calibration under this name too")


class SourceRequest(BaseModel):
    source: str


class PolicyRequest(BaseModel):
    policy: str


class MotionRequest(BaseModel):
    motion: str


class RecordingRequest(BaseModel):
    task: str = ""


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
        token: Required bearer token, or None on loopback.
        command_timeout_s: How long a request waits for the loop to apply its command.
        recordings: The episode store, for listing episodes (None: no recording support).
    """
    app = FastAPI(title="ExtremControl console API", version=API_VERSION,
                  description="Control the simulated G1 teleoperation server.")

    def check_token(request: Request) -> None:
        if token is None:
            return
        header = request.headers.get("authorization", "")
        expected = f"Bearer {token}"
        if not hmac.compare_digest(header.encode("utf-8", "surrogateescape"),
                                   expected.encode()):
            raise HTTPException(status_code=401, detail="missing or wrong bearer token")

    guard = [Depends(check_token)]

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

    @app.get("/api/status", dependencies=guard)
    def status() -> dict:
        snap = loop.snapshot
        return _jsonable({"time_s": snap.time_s, "tick": snap.tick, "safety": snap.safety,
                          "safety_reason": snap.safety_reason, **snap.status})

    @app.get("/api/registry", dependencies=guard)
    def registry() -> dict:
        """What this server can run: the policy and source registries and the motions."""
        return {"policies": [{"name": s.name, "usage": s.usage, "summary": s.summary,
                              "argument": s.argument, "base_mode": s.base_mode}
                             for s in registered_policies()],
                "sources": [{"name": s.name, "usage": s.usage, "summary": s.summary,
                             "argument": s.argument} for s in registered_sources()],
                "seen_sources": loop.known_sources(),
                "motions": list(MOTIONS)}

    @app.get("/api/streams", dependencies=guard)
    def streams() -> dict:
        health = {name: vars(h) if hasattr(h, "__dict__") else h._asdict()
                  for name, h in loop.store.health().items()}
        return _jsonable({"active": loop.source, "streams": health,
                          "rejected": loop.store.rejected()})

    @app.get("/api/metrics", dependencies=guard)
    def metrics() -> dict:
        return _jsonable({"stage_latency_ms": loop.timing.summary(last=3000),
                          "latency": loop.snapshot.status.get("latency"),
                          "tracking": loop.tracking_means(recent=True),
                          "deadline_misses": loop.deadline_misses, "stalls": loop.stalls,
                          "rtf": loop.snapshot.status.get("rtf")})

    @app.get("/api/state", dependencies=guard)
    def state() -> dict:
        snap = loop.snapshot
        return _jsonable({"time_s": snap.time_s, "q": snap.q, "q_target": snap.q_target,
                          "joint_names": list(loop.sim.joint_names),
                          "link_positions": snap.link_positions,
                          "target_positions": snap.target_positions})

    @app.post("/api/calibrate", dependencies=guard)
    def calibrate_now(body: CalibrateRequest | None = None) -> dict:
        return run(cmd.Calibrate(operator=body.operator if body else None))

    @app.get("/api/calibrations", dependencies=guard)
    def calibrations() -> dict:
        store = loop.calibrations
        return {"names": store.names() if store is not None else []}

    @app.post("/api/calibrations", dependencies=guard)
    def save_calibration(body: NameRequest) -> dict:
        return run(cmd.SaveCalibration(body.name))

    @app.post("/api/calibrations/{name}/load", dependencies=guard)
    def load_calibration(name: str) -> dict:
        return run(cmd.LoadCalibration(name))

    @app.get("/api/tuning", dependencies=guard)
    def get_tuning() -> dict:
        return _jsonable(loop.tuning.as_dict())

    @app.post("/api/tuning", dependencies=guard)
    def set_tuning(body: TuningRequest) -> dict:
        return run(cmd.SetTuning(**body.model_dump()))

    @app.post("/api/source", dependencies=guard)
    def set_source(body: SourceRequest) -> dict:
        return run(cmd.SetSource(body.source))

    @app.post("/api/policy", dependencies=guard)
    def set_policy(body: PolicyRequest) -> dict:
        return run(cmd.SetPolicy(body.policy))

    @app.post("/api/motion", dependencies=guard)
    def set_motion(body: MotionRequest) -> dict:
        return run(cmd.SetMotion(body.motion))

    @app.post("/api/resume", dependencies=guard)
    def resume() -> dict:
        return run(cmd.Resume())

    for action in ("start", "stop", "discard"):
        def recording(body: RecordingRequest | None = None, _action: str = action) -> dict:
            return run(cmd.Recording(_action, task=body.task if body else ""))

        app.post(f"/api/recording/{action}", dependencies=guard,
                 name=f"recording_{action}")(recording)

    @app.get("/api/episodes", dependencies=guard)
    def episodes() -> dict:
        if recordings is None:
            return {"episodes": []}
        return _jsonable({"episodes": recordings.list_episodes()})

    return app
