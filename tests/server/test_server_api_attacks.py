"""An attack set against the control API of a real TeleopServer (loopback only, with a token).

Every test here sends what a hostile or broken client could send (no or a wrong token, oversized
bodies, overlong fields, names that try to leave their folder, many commands at once) and then
checks that the answer is a 4xx, never a 500, and that nothing changed that should not have: the
tuning, the calibrations, the recordings, the source, the policy, the files in the data folder.
Requests are counted and bounded: a few hundred per test, bodies of a few MB at most.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from pathlib import Path
from urllib.parse import quote

import httpx
import pytest

from server.app.api import (
    MAX_BODY_BYTES,
    MAX_MOTION_CHARS,
    MAX_NAME_CHARS,
    MAX_SPEC_CHARS,
    MAX_TASK_CHARS,
)
from server.app.runtime import ServeCfg, TeleopServer
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint

TOKEN = "Ex7rem-Token_42"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DOCS_ROUTES = ("/docs", "/redoc", "/openapi.json", "/docs/oauth2-redirect")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Api:
    """The running server, its base URL, data folder and an authorised client."""

    def __init__(self, server: TeleopServer, url: str, data_dir: Path):
        self.server, self.url, self.data_dir = server, url, data_dir
        self.client = httpx.Client(base_url=url, headers=AUTH, timeout=15.0)

    def bare(self) -> httpx.Client:
        """A client that sends no token unless told to."""
        return httpx.Client(base_url=self.url, timeout=15.0)

    def files(self) -> set[str]:
        """Every file under the data folder, relative (the recorder's lock file included)."""
        return {str(p.relative_to(self.data_dir)) for p in self.data_dir.rglob("*")
                if p.is_file()}

    def state(self) -> dict:
        """What a refused request must leave as it was."""
        status = self.client.get("/api/status").json()
        return {"tuning": self.client.get("/api/tuning").json(),
                "calibrations": self.client.get("/api/calibrations").json()["names"],
                "episodes": [e["id"] for e in self.client.get("/api/episodes").json()["episodes"]],
                "source": status["source"], "policy": status["policy"],
                "motion": status.get("motion"),
                "recording": (status.get("recording") or {}).get("recording"),
                "files": self.files()}

    def tick(self) -> int:
        return int(self.client.get("/api/status").json()["tick"])


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("data")
    cfg = ServeCfg(zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=free_port(),
                   console=False, data_dir=data_dir, expose=True, token=TOKEN,
                   realtime_priority=0, publish_state=False)
    assert cfg.host == "127.0.0.1"  # loopback only, whatever `expose` allows
    server = TeleopServer(cfg).start()
    api = Api(server, f"http://127.0.0.1:{cfg.api_port}", data_dir)
    deadline = time.monotonic() + 60
    while not api.client.get("/api/status").json().get("calibrated"):
        assert time.monotonic() < deadline, "the server never calibrated"
        time.sleep(0.2)
    yield api
    api.client.close()
    server.stop()


def endpoints(api: Api) -> list[tuple[str, str, dict | None]]:
    """(method, path, body) of every route of the app, each POST with a body that would change
    something if it were accepted; the documentation routes too."""
    spec = api.client.get("/openapi.json").json()
    bodies = {"/api/calibrate": {"operator": "intruder"},
              "/api/calibrations": {"name": "intruder"},
              "/api/tuning": {"eta_arms": 0.31, "omega_n": 11.0},
              "/api/source": {"source": "nobody"}, "/api/policy": {"policy": "ik"},
              "/api/motion": {"motion": "squat"},
              "/api/recording/start": {"task": "intrusion"}}
    out = []
    for path, methods in spec["paths"].items():
        for method in methods:
            concrete = path.replace("{name}", "intruder")
            out.append((method.upper(), concrete, bodies.get(path)))
    assert len(out) >= 19, out  # every route of the API, not a few
    return out + [("GET", route, None) for route in DOCS_ROUTES] + [("GET", "/nowhere", None)]


TOKEN_VARIANTS = {
    "missing": [],
    "wrong": [("Authorization", "Bearer not-the-token")],
    "empty header": [("Authorization", "")],
    "no token": [("Authorization", "Bearer")],  # "Bearer " is "Bearer" once HTTP strips it
    "no scheme": [("Authorization", TOKEN)],
    "basic scheme": [("Authorization", f"Basic {TOKEN}")],
    "token scheme": [("Authorization", f"Token {TOKEN}")],
    "scheme case": [("Authorization", f"bearer {TOKEN}")],
    "token case": [("Authorization", f"Bearer {TOKEN.swapcase()}")],
    "doubled space": [("Authorization", f"Bearer  {TOKEN}")],
    "no space": [("Authorization", f"Bearer{TOKEN}")],
    "prefix": [("Authorization", f"Bearer {TOKEN[:-1]}")],
    "suffix": [("Authorization", f"Bearer {TOKEN}x")],
    "extra word": [("Authorization", f"Bearer {TOKEN} {TOKEN}")],
    "two headers": [("Authorization", "Bearer wrong"), ("Authorization", f"Bearer {TOKEN}")],
    "other header": [("X-Api-Token", TOKEN), ("Cookie", f"token={TOKEN}")],
}


@pytest.mark.parametrize("variant", sorted(TOKEN_VARIANTS))
def test_every_route_refuses_a_request_without_exactly_the_token(api, variant):
    before = api.state()
    routes = endpoints(api)
    with api.bare() as bare:
        for method, path, body in routes:
            # A token in the query string is no token.
            response = bare.request(method, path, json=body, headers=TOKEN_VARIANTS[variant],
                                    params={"token": TOKEN, "access_token": TOKEN})
            assert response.status_code == 401, (variant, method, path, response.text)
            assert response.headers.get("www-authenticate") == "Bearer"
            assert "token" in response.json()["detail"]
    assert api.state() == before


def test_the_docs_routes_answer_with_the_token(api):
    for route in ("/docs", "/redoc", "/openapi.json"):
        assert api.client.get(route).status_code == 200, route
    assert "/api/tuning" in api.client.get("/openapi.json").json()["paths"]


# ---------------------------------------------------------------------------- body sizes
def _resident_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/self/status")


class PeakResident:
    """The peak resident memory of this process (the server runs in it) over a block [KiB]:
    the kernel's high-water mark, reset on entry where it can be, else a sampling thread."""

    def __enter__(self) -> PeakResident:
        try:
            Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to VmRSS
            self.hwm = True
        except OSError:
            self.hwm = False
        self.start = _resident_kib("VmRSS")
        self.peak = self.start
        self._done = threading.Event()
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        self._sampler.start()
        return self

    def _sample(self) -> None:
        while not self._done.wait(0.002):
            self.peak = max(self.peak, _resident_kib("VmRSS"))

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._sampler.join()
        if self.hwm:
            self.peak = max(self.peak, _resident_kib("VmHWM"))

    @property
    def growth_mib(self) -> float:
        return (self.peak - self.start) / 1024


def _chunks(total: int, piece: bytes):
    """`total` bytes as repeats of one chunk (the client holds no copy of the body)."""
    sent = 0
    while sent < total:
        chunk = piece[:total - sent]
        sent += len(chunk)
        yield chunk


BIG = 6 * 1024 * 1024  # bytes: a few MB, 96 times the limit


def test_oversized_bodies_are_refused_with_413_unread_and_memory_stays_flat(api):
    before = api.state()
    tick = api.tick()
    # A body that would be a valid tuning, padded to over the limit: refused as a whole.
    padded = b'{"eta_arms": 0.33' + b" " * MAX_BODY_BYTES + b"}"
    piece = b'{"task": "' + b"x" * (64 * 1024 - 10)
    declared = {"Content-Length": str(BIG)}
    requests = [  # (path, body, headers); bodies made anew for each request
        # declared by Content-Length: refused before anything is read
        ("/api/tuning", lambda: padded, {}),
        ("/api/recording/start", lambda: _chunks(BIG, piece), declared),
        ("/api/calibrations", lambda: _chunks(BIG, piece), declared),
        # chunked, no length: refused while it is read
        ("/api/recording/start", lambda: _chunks(BIG, piece), {}),
        ("/api/tuning", lambda: _chunks(BIG, b" " * 65536), {}),
        ("/api/calibrate", lambda: _chunks(BIG, piece), {}),
    ]
    with PeakResident() as resident:
        for path, body, headers in requests * 2:
            response = api.client.post(path, content=body(), headers=headers)
            assert response.status_code == 413, (path, response.text)
            assert str(MAX_BODY_BYTES) in response.json()["detail"]
    # 12 bodies of 6 MB: kept or parsed, each would have taken > 12 MB at once.
    assert resident.growth_mib < 6.0, resident.growth_mib
    # The connection is still good for a request just at the limit.
    head = b'{"eta_arms": %r' % before["tuning"]["eta"]["arms"]  # a 200 that changes nothing
    exact = head + b" " * (MAX_BODY_BYTES - len(head) - 1) + b"}"
    assert len(exact) == MAX_BODY_BYTES
    response = api.client.post("/api/tuning", content=exact,
                               headers={"Content-Type": "application/json"})
    assert response.status_code == 200, response.text
    assert api.state() == before
    assert api.tick() > tick


# ---------------------------------------------------------------------------- field sizes
OVERLONG = [
    ("/api/calibrations", {"name": "n" * (MAX_NAME_CHARS + 1)}),
    ("/api/calibrate", {"operator": "o" * (MAX_NAME_CHARS + 1)}),
    ("/api/recording/start", {"task": "t" * (MAX_TASK_CHARS + 1)}),
    ("/api/source", {"source": "replay:" + "/d" * (MAX_SPEC_CHARS // 2)}),
    ("/api/policy", {"policy": "checkpoint:" + "/d" * (MAX_SPEC_CHARS // 2)}),
    ("/api/motion", {"motion": "m" * (MAX_MOTION_CHARS + 1)}),
]


@pytest.mark.parametrize("path, body", OVERLONG, ids=[p for p, _ in OVERLONG])
def test_overlong_fields_are_refused_with_422_and_change_nothing(api, path, body):
    before = api.state()
    response = api.client.post(path, json=body)
    assert response.status_code == 422, response.text
    assert "at most" in json.dumps(response.json()["detail"])
    assert api.state() == before


def test_an_overlong_name_in_the_path_is_refused(api):
    before = api.state()
    response = api.client.post(f"/api/calibrations/{'n' * (MAX_NAME_CHARS + 1)}/load")
    assert response.status_code == 422
    assert api.state() == before


@pytest.mark.parametrize("path, content", [
    ("/api/tuning", b'{"eta_arms": NaN}'),
    ("/api/tuning", b'{"eta_arms": Infinity}'),
    ("/api/tuning", b'{"eta_arms": -Infinity, "omega_n": 12}'),
    ("/api/tuning", b'{"omega": 12}'),                  # a typo must not be a silent 200
    ("/api/tuning", b'{"eta_arms": 0.5, "eta_arms_x": 1}'),
    ("/api/tuning", b'[0.5]'),
    ("/api/tuning", b'{"eta_arms": "half"}'),
    ("/api/tuning", b'{"eta_arms": 0.5'),               # not JSON
    ("/api/tuning", b'\xff\xfe{}'),
    ("/api/tuning", b"[" * 20000 + b"]" * 20000),        # deep nesting, within the size limit
    ("/api/calibrations", b'{"name": null}'),
    ("/api/calibrations", b'{"name": ["op"]}'),
    ("/api/recording/start", b'{"task": {"x": 1}}'),
    ("/api/source", b'{}'),
], ids=lambda v: v if isinstance(v, str) else v[:24].decode("latin-1"))
def test_malformed_bodies_are_refused_and_change_nothing(api, path, content):
    before = api.state()
    response = api.client.post(path, content=content,
                               headers={"Content-Type": "application/json"})
    assert response.status_code in (400, 422), response.text
    assert api.state() == before


# ---------------------------------------------------------------------------- names
BAD_NAMES = ["ok\n", "ok\r", "ok\n.json", "a/b", "../escape", "..", ".", "/abs", "a\\b",
             "a\x00b", "\x00", "", " ok", "ok ", "-dash", ".hidden", "t\u00e9st", "a:b",
             "ok\t", "..\n"]


@pytest.mark.parametrize("name", BAD_NAMES, ids=[repr(n) for n in BAD_NAMES])
def test_bad_names_are_refused_and_create_no_file(api, name):
    before = api.state()
    saved = api.client.post("/api/calibrations", json={"name": name})
    assert saved.status_code == 422, saved.text
    calibrated = api.client.post("/api/calibrate", json={"operator": name})
    assert calibrated.status_code == 422, calibrated.text
    loaded = api.client.post(f"/api/calibrations/{quote(name, safe='')}/load")
    assert loaded.status_code in (404, 405, 422), loaded.text
    assert api.state() == before  # the data folder's listing included


def test_a_trailing_newline_in_a_path_name_is_refused(api):
    before = api.state()
    for raw in ("ok%0A", "ok%0A.json", "..%2Fescape", "%00", "a%2F..%2F..%2Fb", "%2E%2E"):
        response = api.client.post(f"/api/calibrations/{raw}/load")
        assert response.status_code in (404, 422), (raw, response.text)
    assert api.state() == before


def test_a_good_name_still_saves_where_it_should(api):
    """The refusals above are not a store that refuses everything."""
    before = api.files()
    assert api.client.post("/api/calibrations", json={"name": "good.name-1"}).status_code == 200
    added = api.files() - before
    assert added == {"calibrations/good.name-1.json"}
    assert "good.name-1" in api.client.get("/api/calibrations").json()["names"]


# ---------------------------------------------------------------------------- concurrency
TUNED = ("eta_arms", "eta_legs", "eta_waist", "eta_indirect")
THREADS, PER_THREAD = 8, 20


def _tuning_script(field: str) -> tuple[list, float]:
    script, last = [], math.nan
    for k in range(PER_THREAD):
        if k % 2 == 0:
            last = round(0.1 + 0.03 * k + 0.001 * TUNED.index(field), 4)
            script.append(("/api/tuning", {"json": {field: last}}, AUTH, 200))
        else:
            script.append([
                ("/api/tuning", {"json": {field: 2.0}}, AUTH, 422),
                ("/api/tuning", {"content": f'{{"{field}": NaN}}'.encode(),
                                 "headers": {"Content-Type": "application/json"}}, AUTH, 422),
                ("/api/tuning", {"json": {field: 0.2, "typo": 1}}, AUTH, 422),
                ("/api/tuning", {"json": {field: 0.2}}, {"Authorization": "Bearer x"}, 401),
                ("/api/tuning", {"content": b'{"%s": 0.2' % field.encode()
                                 + b" " * MAX_BODY_BYTES + b"}"}, AUTH, 413),
            ][k % 5])
    return script, last


def _naming_script(thread: int) -> tuple[list, set[str]]:
    script, valid = [], set()
    for k in range(PER_THREAD):
        name = f"conc{thread}_{k}"
        if k % 2 == 0:
            valid.add(name)
            script.append(("/api/calibrations", {"json": {"name": name}}, AUTH, 200))
        else:
            script.append([
                ("/api/calibrations", {"json": {"name": name + "\n"}}, AUTH, 422),
                ("/api/calibrations", {"json": {"name": "../" + name}}, AUTH, 422),
                ("/api/calibrations", {"json": {"name": name * 10}}, AUTH, 422),
                ("/api/calibrations", {"json": {"name": name}}, {}, 401),
                (f"/api/calibrations/{name}/load", {}, AUTH, 422),  # not saved: unknown
            ][k % 5])
    return script, valid


def test_concurrent_valid_and_invalid_commands(api):
    before = api.state()
    tick = api.tick()
    scripts, expected_eta, expected_names = [], {}, set()
    for field in TUNED:
        script, last = _tuning_script(field)
        scripts.append(script)
        expected_eta[field] = last
    for thread in range(THREADS - len(TUNED)):
        script, valid = _naming_script(thread)
        scripts.append(script)
        expected_names |= valid
    answers: list[tuple[str, int, int, str]] = []
    lock = threading.Lock()
    start = threading.Barrier(len(scripts))

    def client(script) -> None:
        with api.bare() as http:
            start.wait(timeout=30)
            for path, kwargs, headers, expected in script:
                response = http.post(path, headers={**headers, **kwargs.pop("headers", {})},
                                     **kwargs)
                with lock:
                    answers.append((path, expected, response.status_code, response.text[:200]))

    threads = [threading.Thread(target=client, args=(s,), daemon=True) for s in scripts]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert not any(t.is_alive() for t in threads), "a client hung"
    assert len(answers) == THREADS * PER_THREAD
    assert not [a for a in answers if a[2] >= 500], "a 5xx answer"
    wrong = [a for a in answers if a[1] != a[2]]
    assert not wrong, wrong[:5]
    # The loop kept ticking, and the state is what the valid commands say.
    assert api.tick() > tick
    tuning = api.client.get("/api/tuning").json()
    assert {f"eta_{g}": v for g, v in tuning["eta"].items()} | {
        "eta_indirect": tuning["eta_indirect"]} == pytest.approx(expected_eta)
    names = set(api.client.get("/api/calibrations").json()["names"])
    assert names == set(before["calibrations"]) | expected_names
    added = api.files() - before["files"]
    assert added == {f"calibrations/{n}.json" for n in expected_names}
    after = api.state()
    for key in ("episodes", "source", "policy", "motion", "recording"):
        assert after[key] == before[key], key
    # Running, or held only because the in-process stream went stale while 16 clients kept both
    # cores busy (the safe hold doing its job, as in one CI run on a slow VM; under two CI runs
    # at once the hold outlasted its timeout and went on to damped, for the same reason); never
    # held or damped for anything a command did.
    status = api.client.get("/api/status").json()
    assert status["safety"] == "running" or (
        status["safety"] in ("hold", "damped") and "stale" in status["safety_reason"]), \
        status["safety_reason"]
    api.client.post("/api/tuning", json={"eta": 0.9, "eta_indirect": 0.0}).raise_for_status()


# ---------------------------------------------------------------------------- the recorder
def test_the_recorder_refuses_a_long_task_from_any_client(tmp_path):
    """The console sends the task straight to the recorder: it checks the length itself."""
    from recordings.errors import RecordingError
    from recordings.recorder import Recorder

    recorder = Recorder(tmp_path)
    try:
        meta = {"joint_names": ["a"], "policy_hz": 50.0}
        with pytest.raises(RecordingError, match=str(MAX_TASK_CHARS)):
            recorder.start("t" * (MAX_TASK_CHARS + 1), None, meta)
        assert not recorder.is_recording
        assert not list(tmp_path.glob("episodes/*"))
        episode = recorder.start("t" * MAX_TASK_CHARS, None, meta)
        recorder.discard()
        assert episode
    finally:
        recorder.close()
