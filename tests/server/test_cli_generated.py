"""The command line generated from the config dataclasses: every loop and safety setting is
reachable, the documented flags keep their meaning, the defaults are the dataclasses' own, bad
values are one-line errors, and `--body-map` reaches the FrameStore."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from console.config import ConsoleCfg
from recordings.recorder import RecorderCfg
from server.app.headless import HeadlessCfg
from server.app.runtime import ServeCfg
from server.app.stand import StandCfg
from server.cli.generate import UsageError, attribute_docs
from server.cli.main import main
from server.cli.publish_command import parse_publish
from server.cli.serve_command import serve_configs
from server.cli.stand_command import stand_config
from server.io.ingest import FrameStore, load_body_maps
from server.io.replay_format import ReplayWriter
from server.loop.safety import SafetyCfg
from server.loop.teleop_loop import LoopCfg
from server.operators.publisher import PublishCfg
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

ROOT = Path(__file__).resolve().parents[2]


def assert_same_config(got, expected, path="cfg"):
    """Field by field (HumanBody holds an array, so == on the dataclasses does not work)."""
    assert type(got) is type(expected), path
    for f in dataclasses.fields(expected):
        a, b = getattr(got, f.name), getattr(expected, f.name)
        if dataclasses.is_dataclass(b):
            assert_same_config(a, b, f"{path}.{f.name}")
        elif isinstance(b, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f"{path}.{f.name}")
        else:
            assert a == b and type(a) is type(b), (f"{path}.{f.name}", a, b)


# ----------------------------------------------------------------------------- reachability
# The flag of each field, as the README and docs name them (renames spelled out here, on purpose
# not read from the CLI's table).
LOOP_RENAMES = {"gains_file": "--gains", "realtime": "--fast",
                "throw_speed_mps": "--throw-speed"}
# Values a flag can set that differ from any default; str fields need a valid choice.
STR_VALUES = {"policy": "loco-ik", "source": "mocap", "base_mode": "fixed",
              "gains_file": "gains.json", "target_velocity": "backward", "scene": "paddle",
              "fallback_policy": "loco-ik"}


def _setting(name: str, default, flag: str) -> tuple[list[str], object]:
    """(argv, expected value) that sets the field to something other than its default."""
    if flag == "--fast":
        return ["--fast"], False
    if name in STR_VALUES:
        return [flag, STR_VALUES[name]], STR_VALUES[name]
    if isinstance(default, bool):
        if default:  # --no-x, or --safety.no-x under a prefix
            prefix, dot, leaf = flag.removeprefix("--").rpartition(".")
            return [f"--{prefix}{dot}no-{leaf}"], False
        return [flag], True
    if isinstance(default, int):
        return [flag, str(default + 3)], default + 3
    if isinstance(default, float):
        value = default * 1.5 + 0.25
        return [flag, repr(value)], value
    pytest.fail(f"no test value for the new field {name!r} = {default!r}: add one above")


def _flag(name: str) -> str:
    return LOOP_RENAMES.get(name, f"--{name.replace('_', '-')}")


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(LoopCfg)
                                   if f.name != "safety"])
def test_every_loop_field_is_a_flag_that_changes_the_servers_config(field):
    default = getattr(LoopCfg(), field)
    argv, value = _setting(field, default, _flag(field))
    cfg = serve_configs(["--headless", *argv])  # --fast only goes with --headless
    assert isinstance(cfg, HeadlessCfg)
    assert getattr(cfg.loop, field) == value
    if field != "realtime":
        assert getattr(serve_configs(argv).loop, field) == value


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(SafetyCfg)])
def test_every_safety_field_is_a_prefixed_flag(field):
    default = getattr(SafetyCfg(), field)
    flag = f"--safety.{field.replace('_', '-')}"
    argv, value = _setting(field, default, flag)
    for cfg in (serve_configs(argv), serve_configs(["--headless", *argv])):
        assert getattr(cfg.loop.safety, field) == value
        others = {f.name for f in dataclasses.fields(SafetyCfg)} - {field}
        assert all(getattr(cfg.loop.safety, o) == getattr(SafetyCfg(), o) for o in others)


def test_recorder_and_console_settings_reach_the_server_config():
    cfg = serve_configs(["--recorder.flush-interval-s", "0.2", "--recorder.no-fsync",
                         "--recorder.compression", "lz4", "--console.render-hz", "12",
                         "--console.camera-offset-m", "1", "2", "3", "--no-console"])
    assert cfg.recorder == RecorderCfg(flush_interval_s=0.2, fsync=False, compression="lz4")
    assert cfg.console_cfg == ConsoleCfg(render_hz=12.0, camera_offset_m=(1.0, 2.0, 3.0))
    assert cfg.console is False


# ------------------------------------------------------------------ the documented flags
DOCUMENTED = [
    (["--omega-n", "12"], "loop.omega_n", 12.0),
    (["--eta", "0.8"], "loop.eta", 0.8),
    (["--policy", "loco-ik"], "loop.policy", "loco-ik"),
    (["--policy-hz", "100"], "loop.policy_hz", 100.0),
    (["--timestep", "0.005"], "loop.timestep", 0.005),
    (["--base-mode", "free"], "loop.base_mode", "free"),
    (["--source", "replay:take.jsonl"], "loop.source", "replay:take.jsonl"),
    (["--gains", "g.json"], "loop.gains_file", "g.json"),
    (["--no-gravity-compensation"], "loop.gravity_compensation", False),
    (["--no-coupling-compensation"], "loop.coupling_compensation", False),
    (["--motion", "walk_turn"], "operator.motion.motion", "walk_turn"),
    (["--frequency", "0.3"], "operator.motion.frequency_hz", 0.3),
    (["--amplitude", "0.2"], "operator.motion.amplitude_m", 0.2),
    (["--style", "steamvr"], "operator.style", "steamvr"),
    (["--stream-hz", "60"], "operator.rate_hz", 60.0),
    (["--operator-height", "1.6"], "operator.body.height_m", 1.6),
    (["--arm-length", "0.6"], "operator.body.arm_length_m", 0.6),
    (["--listen", "tcp/127.0.0.1:7500", "tcp/127.0.0.1:7501"], "zenoh.listen",
     ["tcp/127.0.0.1:7500", "tcp/127.0.0.1:7501"]),
    (["--listen"], "zenoh.listen", []),
    (["--connect", "tcp/10.0.0.2:7447"], "zenoh.connect", ["tcp/10.0.0.2:7447"]),
    (["--zenoh-config", "z.json5"], "zenoh.config_file", "z.json5"),
    (["--calibration", "c.json"], "calibration_file", "c.json"),
    (["--body-map", "mocap=m.json", "--body-map", "vr=v.json"], "body_maps",
     {"mocap": "m.json", "vr": "v.json"}),
]
SERVER_ONLY = [
    (["--host", "0.0.0.0"], "host", "0.0.0.0"),
    (["--port", "9000"], "console_port", 9000),
    (["--api-port", "9001"], "api_port", 9001),
    (["--expose"], "expose", True),
    (["--token", "secret"], "token", "secret"),
    (["--no-console"], "console", False),
    (["--rt-priority", "0"], "realtime_priority", 0),
    (["--data-dir", "/tmp/x"], "data_dir", Path("/tmp/x")),
]
HEADLESS_ONLY = [
    (["--duration", "5"], "duration_s", 5.0),
    (["--fast"], "loop.realtime", False),
]


def _get(cfg, path: str):
    for part in path.split("."):
        cfg = getattr(cfg, part)
    return cfg


@pytest.mark.parametrize(("argv", "path", "value"), DOCUMENTED + SERVER_ONLY)
def test_documented_serve_flags_keep_their_meaning(argv, path, value):
    assert _get(serve_configs(argv), path) == value


@pytest.mark.parametrize(("argv", "path", "value"), DOCUMENTED + HEADLESS_ONLY)
def test_documented_headless_flags_keep_their_meaning(argv, path, value):
    assert _get(serve_configs(["--headless", *argv]), path) == value


def test_publish_and_stand_flags_keep_their_meaning():
    args = parse_publish(["--quiet", "--source", "vr", "--style", "steamvr", "--motion", "reach",
                          "--rate", "60", "--duration", "inf", "--height", "1.8",
                          "--arm-length", "0.7", "--connect", "tcp/127.0.0.1:7500",
                          "--connect", "tcp/127.0.0.1:7501", "--wait", "20", "--stamp", "send",
                          "--basis", "zup", "--frequency", "0.4", "--amplitude", "0.05",
                          "--calibration-s", "1"])
    assert args.quiet
    assert args.publish == PublishCfg(
        source="vr", style="steamvr", motion="reach", rate_hz=60.0, duration_s=None,
        height_m=1.8, arm_length_m=0.7, connect=["tcp/127.0.0.1:7500", "tcp/127.0.0.1:7501"],
        wait_s=20.0, stamp="send", basis="zup", frequency_hz=0.4, amplitude_m=0.05,
        calibration_s=1.0)
    assert stand_config(["--duration", "2", "--fast", "--base-mode", "fixed", "--omega-n", "8",
                         "--timestep", "0.002"]) == StandCfg(
        duration_s=2.0, realtime=False, base_mode="fixed", omega_n=8.0, timestep=0.002)


# ------------------------------------------------------------------------------ defaults
def test_the_cli_defaults_are_the_dataclass_defaults():
    assert_same_config(serve_configs([]), ServeCfg())
    assert_same_config(serve_configs(["--headless"]), HeadlessCfg())
    assert_same_config(parse_publish([]).publish, PublishCfg())
    assert_same_config(stand_config([]), StandCfg())
    # The one realtime priority default, as the README documents it.
    assert ServeCfg().realtime_priority == 20


def test_help_texts_come_from_the_attributes_sections():
    # Both docstring layouts in the project: summary line first, and "Attributes:" first.
    assert attribute_docs(LoopCfg)["gains_file"].startswith("Effective inertias M_eff per joint")
    assert "(docs/dynamics.md)" not in attribute_docs(LoopCfg)["max_catchup_s"]
    from server.io.zenoh_config import ZenohCfg

    assert attribute_docs(ZenohCfg)["config_file"].startswith("A zenoh JSON5 configuration")
    assert attribute_docs(HumanBody)["height_m"] == "Stature."
    assert set(attribute_docs(SafetyCfg)) == {f.name for f in dataclasses.fields(SafetyCfg)}
    assert attribute_docs(MotionCfg)["amplitude_m"].startswith("Amplitude of the reciprocating")


def test_help_is_generated_and_readable():
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "100"}
    top = subprocess.run([sys.executable, "-m", "server.cli", "--help"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    assert top.returncode == 0 and "serve" in top.stdout and "publish" in top.stdout
    serve = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--help"], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=120)
    assert serve.returncode == 0, serve.stderr
    text = serve.stdout
    for flag in ("--headless", "--fast", "--eta", "--omega-n", "--body-map", "--rt-priority",
                 "--safety.stale-after-s", "--recorder.fsync", "--console.render-hz",
                 "--no-console", "--listen", "--zenoh-config", "--stream-hz"):
        assert flag in text, flag
    # The docstrings are the help; the registries name the policies, sources and motions.
    assert "A stream whose newest frame is older than this is stale" in text
    for name in ("loco-ik", "checkpoint:PATH", "replay:FILE", "walk_turn"):
        assert name in text, name
    assert "(default: 20)" in text


# --------------------------------------------------------------------------- bad values
@pytest.mark.parametrize(("argv", "expected"), [
    (["serve", "--eta", "abc"], "--eta"),
    (["serve", "--motion", "moonwalk"], "moonwalk"),
    (["serve", "--style", "vicon"], "vicon"),
    (["serve", "--no-such-flag"], "--no-such-flag"),
    (["serve", "--body-map", "mocap"], "SOURCE=FILE"),
    (["serve", "--fast"], "--headless"),
    (["serve", "--rt-priority", "150"], "--rt-priority"),
    (["serve", "--frequency", "50"], "frequency_hz"),
    (["publish", "--rate", "fast"], "--rate"),
    (["stand", "--base-mode", "floating"], "floating"),
])
def test_a_bad_value_is_a_one_line_error(capsys, argv, expected):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert expected in err and "Traceback" not in err, err
    assert err.startswith(f"extremcontrol {argv[0]}: error: ")
    assert len(err.strip().splitlines()) == 1, err
    assert out == ""


def test_parse_errors_are_usage_errors():
    with pytest.raises(UsageError, match="--timestep"):
        serve_configs(["--timestep", "1ms"])


# ------------------------------------------------------------------------------ body maps
RENAMED = {"pelvis": "Skeleton1_Hip", "right_hand": "RightHandRB"}
BODY_MAP = {"links": {"Skeleton1_Hip": "pelvis", "torso": "torso", "left_hand": "left_hand",
                      "RightHandRB": "right_hand", "left_foot": "left_foot",
                      "right_foot": "right_foot"}}


def _renamed_replay(path: Path, source: str, n: int) -> None:
    """A replay of the synthetic operator whose pelvis and right hand have other names."""
    stream = SyntheticStream(SyntheticOperator(HumanBody(), MotionCfg(motion="reach")),
                             source=source, rate_hz=100.0)
    with ReplayWriter(path) as writer:
        for k in range(n):
            msg = json.loads(stream.payload(k))
            for body in msg["bodies"]:
                body["name"] = RENAMED.get(body["name"], body["name"])
            writer.write(k * 10_000_000, json.dumps(msg).encode())


def test_a_renamed_rigid_body_is_accepted_only_with_its_body_map(tmp_path):
    map_file = tmp_path / "skeleton1.json"
    map_file.write_text(json.dumps(BODY_MAP))
    stream = SyntheticStream(SyntheticOperator(HumanBody(), MotionCfg(motion="reach")),
                             source="mocap")
    msg = json.loads(stream.payload(0))
    for body in msg["bodies"]:
        body["name"] = RENAMED.get(body["name"], body["name"])
    payload = json.dumps(msg).encode()

    cfg = serve_configs(["--source", "mocap", "--body-map", f"mocap={map_file}"])
    mapped = FrameStore(body_maps=load_body_maps(cfg.body_maps))
    plain = FrameStore(body_maps=load_body_maps(serve_configs(["--source", "mocap"]).body_maps))
    assert plain.receive(payload) is None
    assert plain.rejected()["unknown_body"] == sum(plain.rejected().values()) == 1
    frame = mapped.receive(payload)
    assert frame is not None and sum(mapped.rejected().values()) == 0
    # The renamed bodies feed the links the map names: same poses as the operator's own.
    positions, _ = stream.operator.link_poses(0.0)
    np.testing.assert_allclose(frame.positions[[0, 3]], positions[[0, 3]], atol=1e-9)


def test_a_lockstep_headless_run_maps_its_replay_by_the_body_map(tmp_path, capsys):
    replay, report = tmp_path / "take.jsonl", tmp_path / "report.json"
    _renamed_replay(replay, "take", 150)
    map_file = tmp_path / "skeleton1.json"
    map_file.write_text(json.dumps(BODY_MAP))
    argv = ["serve", "--headless", "--fast", "--source", f"replay:{replay}", "--duration", "1.5",
            "--report", str(report), "--body-map", f"take={map_file}"]
    assert main(argv) == 0, capsys.readouterr().err
    result = json.loads(report.read_text())
    assert result["source"] == "take" and sum(result["rejected"].values()) == 0
    assert result["calibrated"]


@pytest.mark.parametrize(("content", "expected"), [
    (None, "No such file"),
    ("{not json", "not JSON"),
    (json.dumps({"links": {"Hip": "spine"}}), "spine"),
])
def test_a_bad_body_map_file_stops_the_start_in_one_line(tmp_path, capsys, content, expected):
    path = tmp_path / "map.json"
    if content is not None:
        path.write_text(content)
    argv = ["serve", "--headless", "--fast", "--duration", "0.5", "--body-map",
            f"mocap={path}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and "'mocap'" in err and str(path) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
