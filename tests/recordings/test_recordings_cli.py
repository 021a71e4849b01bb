"""`extremcontrol export` and `extremcontrol episodes` on real recordings."""

from __future__ import annotations

import json

from recordings import Recorder
from recordings.writer import CLOSE
from server.cli.main import main


def test_export_command_writes_a_dataset_and_reports_user_errors(tmp_path, record, capsys):
    root = tmp_path / "data"
    with Recorder(root) as rec:
        first = record(rec, 20, task="a")
        record(rec, 10, task="b")
    out = tmp_path / "ds"
    assert main(["export", "--format", "lerobot", "--out", str(out), "--root", str(root),
                 first]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 1 and summary["frames"] == 20
    assert json.loads((out / "meta/info.json").read_text())["total_frames"] == 20
    # A user error is one line on stderr and exit status 2, no traceback.
    assert main(["export", "--out", str(out), "--root", str(root)]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "Traceback" not in err
    assert main(["export", "--out", str(tmp_path / "x"), "--root", str(root), "nope"]) == 2
    assert "no episode 'nope'" in capsys.readouterr().err
    # LeRobot's G1 names need the G1's joints (these are synthetic): refused, nothing written.
    assert main(["export", "--out", str(tmp_path / "g1"), "--root", str(root),
                 "--joint-naming", "lerobot_g1"]) == 2
    err = capsys.readouterr().err
    assert "needs the G1's 29 joints" in err and "Traceback" not in err
    assert not (tmp_path / "g1").exists()


def test_episodes_command_lists_and_recovers(tmp_path, record, capsys, meta):
    root = tmp_path / "data"
    rec = Recorder(root)
    done = record(rec, 5)
    rec.start("left open", None, meta)
    # Simulate a crash: the process goes away without closing (release the lock by hand).
    rec._active = None
    rec._queue.put((CLOSE, None))  # stop the writer thread
    rec._writer.thread.join()
    rec._lock_file.close()
    assert main(["episodes", "--root", str(root), "--recover"]) == 0
    captured = capsys.readouterr()
    listed = [json.loads(line) for line in captured.out.splitlines()]
    assert [e["status"] for e in listed] == ["finished", "interrupted"]
    assert listed[0]["id"] == done and "recovered" in captured.err
