"""The control API over real HTTP against a running server (zenoh on loopback, loop thread)."""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from server.app.runtime import ServeCfg, TeleopServer
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    cfg = ServeCfg(zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=free_port(),
                   console=False, data_dir=tmp_path_factory.mktemp("data"))
    server = TeleopServer(cfg).start()
    client = httpx.Client(base_url=f"http://127.0.0.1:{cfg.api_port}", timeout=10.0)
    deadline = time.monotonic() + 30
    while not client.get("/api/status").json().get("calibrated"):
        assert time.monotonic() < deadline, "the server never calibrated"
        time.sleep(0.2)
    yield client
    client.close()
    server.stop()


def test_status_names_policy_base_mode_and_source(api):
    status = api.get("/api/status").json()
    assert status["policy"] == "ik" and status["base_mode"] == "harness"
    assert status["source"] == "synthetic" and status["safety"] == "running"


@pytest.mark.parametrize("body, message", [
    ({"eta": 0.97}, "exceeds the bound"),                 # bound at ω_n = 10: 0.95
    ({"omega_n": 25.0}, "bound"),                         # would put η = 0.9 above 0.875
    ({"eta_arms": -0.2}, "η arms = -0.2 is outside the allowed 0–0.950"),
    ({"omega_n": 100.0}, "ω_n = 100 rad/s is outside the allowed"),
])
def test_tuning_out_of_range_is_refused_and_changes_nothing(api, body, message):
    before = api.get("/api/tuning").json()
    response = api.post("/api/tuning", json=body)
    assert response.status_code == 422
    assert message in response.json()["detail"]
    assert api.get("/api/tuning").json() == before


def test_a_valid_tuning_is_applied(api):
    response = api.post("/api/tuning", json={"eta_arms": 0.5, "omega_n": 12.0})
    assert response.status_code == 200, response.text
    tuning = api.get("/api/tuning").json()
    assert tuning["eta"]["arms"] == 0.5 and tuning["omega_n"] == 12.0
    assert tuning["eta_bound"] == pytest.approx(1 - 12.0 * 0.02 / 4)
    api.post("/api/tuning", json={"eta": 0.9, "omega_n": 10.0}).raise_for_status()


def test_unknown_source_and_policy_are_refused(api):
    response = api.post("/api/source", json={"source": "nobody"})
    assert response.status_code == 422 and "unknown source" in response.json()["detail"]
    response = api.post("/api/policy", json={"policy": "dance"})
    assert response.status_code == 422 and "unknown policy" in response.json()["detail"]
    assert api.get("/api/status").json()["source"] == "synthetic"


def test_calibrate_save_and_load_over_http(api):
    # The synthetic operator is past its calibration pose by now, so the pose check refuses,
    # with a message that says what to fix.
    response = api.post("/api/calibrate")
    assert response.status_code in (200, 422)
    if response.status_code == 422:
        assert "arm" in response.json()["detail"] or "hand" in response.json()["detail"]
    saved = api.post("/api/calibrations", json={"name": "op1"})
    assert saved.status_code == 200, saved.text
    assert api.get("/api/calibrations").json()["names"] == ["op1"]
    assert api.post("/api/calibrations/op1/load").status_code == 200
    assert api.post("/api/calibrations/nobody/load").status_code == 422


def test_openapi_is_served(api):
    spec = api.get("/openapi.json").json()
    assert "/api/tuning" in spec["paths"] and "/api/calibrate" in spec["paths"]


def test_synthetic_motion_can_be_switched_and_unknown_motions_are_refused(api):
    assert api.post("/api/motion", json={"motion": "squat"}).status_code == 200
    response = api.post("/api/motion", json={"motion": "moonwalk"})
    assert response.status_code == 422 and "unknown motion" in response.json()["detail"]
    assert api.post("/api/motion", json={"motion": "reciprocate"}).status_code == 200


def test_a_replay_file_becomes_a_source(api, tmp_path):
    from server.io.replay_format import ReplayWriter
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import SyntheticOperator

    path = tmp_path / "take.jsonl"
    stream = SyntheticStream(SyntheticOperator(), source="recorded")
    with ReplayWriter(path) as writer:
        for n in range(240):  # 2 s at 120 Hz, the operator in the calibration pose
            writer.write(round(n * 1e9 / 120), stream.payload(n))
    assert api.post("/api/source", json={"source": f"replay:{tmp_path / 'nope.jsonl'}"}
                    ).status_code == 422
    response = api.post("/api/source", json={"source": f"replay:{path}"})
    assert response.status_code == 200, response.text
    source = response.json()["source"]
    assert source == "replay_take"
    deadline = time.monotonic() + 20
    while source not in api.get("/api/streams").json()["streams"]:
        assert time.monotonic() < deadline, api.get("/api/status").json().get("replay_error")
        time.sleep(0.1)
    assert api.post("/api/source", json={"source": "synthetic"}).status_code == 200


def test_the_registry_endpoint_lists_what_the_server_can_run(api):
    from policies.policy_registry import policy_usages
    from server.operators.source_registry import registered_sources
    from server.operators.synthetic_operator import MOTIONS

    listed = api.get("/api/registry").json()
    assert [p["usage"] for p in listed["policies"]] == policy_usages()
    assert [s["usage"] for s in listed["sources"]] == [s.usage for s in registered_sources()]
    assert listed["motions"] == list(MOTIONS)
    assert "synthetic" in listed["seen_sources"]  # the running synthetic operator's stream


def test_scene_switch_reset_and_refusals_over_http(api):
    """POST /api/scene switches the task scene (the status lists its objects), reset puts them
    back, an unknown scene or a throw speed out of range is refused and changes nothing."""
    assert api.get("/api/registry").json()["scenes"][1]["name"] == "box"
    response = api.post("/api/scene", json={"scene": "catch", "throw_speed_mps": 5.0})
    assert response.status_code == 200, response.text
    assert response.json() == {"scene": "catch", "throw_speed_mps": 5.0, "objects": ["ball"]}
    deadline = time.monotonic() + 10
    while api.get("/api/scene").json()["scene"] != "catch":
        assert time.monotonic() < deadline
        time.sleep(0.1)
    for path, body, message in (("/api/scene", {"scene": "pong"}, "unknown scene 'pong'"),
                                ("/api/scene/reset", {"throw_speed_mps": 40.0},
                                 "throw speed 40.0 m/s is outside the allowed 1-12 m/s")):
        refused = api.post(path, json=body)
        assert refused.status_code == 422 and message in refused.json()["detail"]
    scene = api.get("/api/scene").json()
    assert scene["scene"] == "catch" and scene["throw_speed_mps"] == 5.0
    assert api.post("/api/scene/reset").status_code == 200
    assert api.post("/api/scene", json={"scene": "none"}).json()["objects"] == []
