"""Record → SIGKILL the recording process mid-episode → restart.

A child process stands in for the server: it records one finished episode, then feeds a second
one at a real 50 Hz pace until it is killed. On restart the finished episode is byte-identical,
the interrupted one is recovered up to about the last second and marked "interrupted", and
nothing raises. Later recordings and recoveries leave both untouched (every file hashed).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.ipc as ipc
import pytest

from recordings import EpisodeReader, Recorder, RecorderCfg
from recordings.raw_input import read_raw_input
from recordings.synthetic_ticks import raw_payload, synthetic_tick

CHILD = textwrap.dedent("""
    import sys, time
    from recordings import Recorder
    from recordings.synthetic_ticks import raw_payload, synthetic_joint_names, synthetic_tick
    meta = {"joint_names": synthetic_joint_names(), "policy_hz": 50.0}
    rec = Recorder(sys.argv[1])
    done = rec.start("finished before the crash", {"version": 1}, meta)
    for k in range(75):
        rec.on_tick(synthetic_tick(k))
        rec.on_raw("synthetic", k, raw_payload(k))
    rec.stop(wait=True)
    print("finished", done, flush=True)
    live = rec.start("killed mid-episode", {"version": 1}, meta)
    print("started", live, flush=True)
    start = time.monotonic()
    k = 0
    while True:  # a 50 Hz loop on absolute deadlines, as the server's
        delay = start + k * 0.02 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        record = synthetic_tick(k)
        rec.on_tick(record)
        rec.on_raw("synthetic", record.wall_ns, raw_payload(k))
        k += 1
        print("fed", k, flush=True)
""")


def _run_child_until_killed(root: Path, tmp_path: Path, feed_ticks: int) -> tuple[str, str, int]:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    child = subprocess.Popen([sys.executable, str(script), str(root)], stdout=subprocess.PIPE,
                             text=True, env=env)
    finished = live = None
    fed = 0
    deadline = time.monotonic() + 60
    try:
        for line in child.stdout:
            word, value = line.split()
            if word == "finished":
                finished = value
            elif word == "started":
                live = value
            elif word == "fed":
                fed = int(value)
                if fed >= feed_ticks:
                    break
            assert time.monotonic() < deadline, "the child did not get going"
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    return finished, live, fed


@pytest.mark.slow
def test_sigkill_mid_episode_then_restart(tmp_path, hashes, record):
    root = tmp_path / "data"
    finished, live, fed = _run_child_until_killed(root, tmp_path, feed_ticks=200)
    finished_dir, live_dir = root / "episodes" / finished, root / "episodes" / live
    before = hashes(finished_dir)
    assert "manifest.json" in before and not (live_dir / "manifest.json").exists()

    with Recorder(root, RecorderCfg(flush_interval_s=0.1)) as rec:  # the restarted server
        assert rec.recover() == [live]
        assert hashes(finished_dir) == before
        reader = EpisodeReader(live_dir)
        assert reader.status == "interrupted"
        recovered = reader.num_ticks
        # At most about the last second (50 ticks) is lost; never more than was fed.
        assert fed - 50 <= recovered <= fed + 5, (fed, recovered)
        # What was recovered is exactly the first ticks, without gaps or damage.
        got = reader.arrays(["tick", "q", "target_positions"])
        np.testing.assert_array_equal(got["tick"], np.arange(1, recovered + 1))
        np.testing.assert_array_equal(got["q"][-1], synthetic_tick(recovered - 1).q)
        raw = list(read_raw_input(reader.raw_path))
        assert raw == [(synthetic_tick(k).wall_ns, raw_payload(k)) for k in range(len(raw))]
        assert abs(len(raw) - recovered) <= 50
        # The recovered ticks file is a clean Arrow stream now, readable by plain Arrow.
        with open(live_dir / "ticks.arrows", "rb") as f:
            assert ipc.open_stream(f).read_all().num_rows == recovered
        assert {e["id"]: e["status"] for e in rec.list_episodes()} == {
            finished: "finished", live: "interrupted"}
        recovered_hashes = hashes(live_dir)

        # Later recordings and another recovery change neither episode.
        record(rec, 40, task="after the crash")
        assert rec.recover() == []
    with Recorder(root) as rec:
        assert rec.recover() == []
    assert hashes(finished_dir) == before
    assert hashes(live_dir) == recovered_hashes


def test_recovery_of_a_torn_episode_never_raises(tmp_path, record, hashes):
    """Damage a crash can leave: a torn last batch, a torn raw line, a half-made folder."""
    root = tmp_path / "data"
    # No time-based flush while recording (an hour's interval): batches then break only when full
    # and at the stop, so where they break does not depend on how busy the machine is.
    with Recorder(root, RecorderCfg(flush_interval_s=3600.0, batch_rows=16)) as rec:
        kept = record(rec, 30, task="kept")
        torn = record(rec, 100, task="torn")
    kept_hashes = hashes(root / "episodes" / kept)
    folder = root / "episodes" / torn
    for name in ("manifest.json", "ticks.arrows", "raw_input.jsonl"):
        (folder / name).chmod(0o644)
    (folder / "manifest.json").unlink()
    ticks = folder / "ticks.arrows"
    data = ticks.read_bytes()
    # 100 rows in batches of 16: six full ones, then the 4 rows written at the stop.
    assert [b.num_rows for b in ipc.open_stream(data)] == [16] * 6 + [4]
    ticks.write_bytes(data[: len(data) - 8 - 300])  # no end marker, last batch torn
    raw = folder / "raw_input.jsonl"
    raw.write_bytes(raw.read_bytes()[:-20])  # last line torn
    (root / "episodes" / ".incoming-20990101-000000.000-abcdef").mkdir()  # crash during start
    (root / "episodes" / "empty-episode").mkdir()  # no episode.json at all

    with Recorder(root) as rec:
        assert sorted(rec.recover()) == sorted([torn, "empty-episode"])
        assert not (root / "episodes" / ".incoming-20990101-000000.000-abcdef").exists()
        reader = EpisodeReader(folder)
        assert reader.status == "interrupted"
        # The torn batch (4 rows) is lost; the six whole ones before it are kept.
        assert reader.num_ticks == 96
        np.testing.assert_array_equal(reader.arrays(["tick"])["tick"], np.arange(1, 97))
        assert len(list(read_raw_input(raw))) == 99
        assert reader.manifest["recovery"]["files"]["ticks.arrows"]["bytes_cut"] > 0
        empty = (root / "episodes" / "empty-episode" / "manifest.json")
        assert empty.is_file() and "errors" in empty.read_text()
    assert hashes(root / "episodes" / kept) == kept_hashes
