"""Fixtures for the recordings tests: a recorder on a temporary root, synthetic episodes."""

from __future__ import annotations

import hashlib
import threading
from pathlib import Path

import pytest

from recordings import Recorder, RecorderCfg
from recordings.synthetic_ticks import raw_payload, synthetic_joint_names, synthetic_tick

META = {"joint_names": synthetic_joint_names(), "policy_hz": 50.0, "policy": "synthetic",
        "base_mode": "fixed", "timestep": 0.001, "source": "synthetic"}
CALIBRATION = {"version": 1, "scale": 0.71, "heading": 0.25}


def record_episode(recorder: Recorder, ticks: int, task: str = "wave", **tick_kwargs) -> str:
    """Record `ticks` synthetic ticks (with one raw message each) and finish the episode."""
    episode = recorder.start(task, CALIBRATION, META)
    for k in range(ticks):
        record = synthetic_tick(k, **tick_kwargs)
        recorder.on_tick(record)
        recorder.on_raw("synthetic", record.wall_ns, raw_payload(k))
    recorder.stop(wait=True)
    return episode


def tree_hashes(folder: Path) -> dict[str, str]:
    """sha256 of every file below `folder`, by relative path."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def recorder(tmp_path):
    # Flush often so the tests do not wait; fsync stays on as in production.
    rec = Recorder(tmp_path / "data", RecorderCfg(flush_interval_s=0.1))
    yield rec
    rec.close()


@pytest.fixture
def record():
    """record(recorder, ticks, task="wave", **synthetic_tick kwargs) -> episode id."""
    return record_episode


@pytest.fixture
def hashes():
    """hashes(folder) -> {relative path: sha256} of every file below it."""
    return tree_hashes


@pytest.fixture
def meta():
    return dict(META)


@pytest.fixture
def calibration():
    return dict(CALIBRATION)


@pytest.fixture
def hold_writer():
    """`hold_writer(recorder)` makes the recorder's writer thread wait before it handles anything
    (a stuck disk): it takes nothing from the queue until the returned lock is released."""
    gates: list[threading.Lock] = []

    def hold(recorder: Recorder) -> threading.Lock:
        gate = threading.Lock()
        gate.acquire()
        handled = recorder._writer.handle

        def stuck(kind, item):
            with gate:
                handled(kind, item)

        recorder._writer.handle = stuck
        gates.append(gate)
        return gate

    yield hold
    for gate in gates:  # a failed test must not leave a writer waiting forever
        if gate.locked():
            gate.release()
