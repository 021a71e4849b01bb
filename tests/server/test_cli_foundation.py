"""The command line's first jobs: the standing simulation and the mapping benchmark."""

from __future__ import annotations

import io
import json

import numpy as np

from server.app.stand import StandCfg, run_stand
from server.bench.mapping_bench import run_mapping_benchmark
from server.cli.main import main


def test_stand_holds_the_free_base_robot_up_and_prints_once_a_second():
    out = io.StringIO()
    summary = run_stand(StandCfg(duration_s=2.0, realtime=False), out=out)
    lines = [line for line in out.getvalue().splitlines() if line.startswith("t ")]
    assert len(lines) == 2
    assert summary["pelvis_height_m"] > 0.75 and summary["pelvis_drift_m"] < 0.05


def test_mapping_benchmark_writes_the_promised_json(tmp_path):
    path = tmp_path / "bench.json"
    assert main(["bench", "mapping", "--frames", "40", "--json", str(path)]) == 0
    result = json.loads(path.read_text())
    for key in ("mapping_us_mean", "mapping_us_median", "mapping_us_p90", "mapping_us_p95",
                "mapping_us_p99", "ik_us_mean", "ik_us_median", "ik_us_p90", "ik_us_p95",
                "ik_us_p99", "speedup", "frames"):
        assert np.isfinite(result[key]), key
    for method in ("mapping", "ik"):  # percentiles in order
        values = [result[f"{method}_us_{q}"] for q in ("median", "p90", "p95", "p99", "max")]
        assert values == sorted(values)
    assert result["frames"] == 40
    assert result["speedup"] == result["ik_us_median"] / result["mapping_us_median"]


def test_user_errors_are_one_line_messages_not_tracebacks(capsys):
    assert main(["bench", "mapping", "--frames", "3", "--json", "-"]) == 2
    err = capsys.readouterr().err
    assert "frames must be at least 10" in err and "Traceback" not in err


def test_benchmark_maps_exactly_the_frames_it_times():
    result = run_mapping_benchmark(frames=20, progress=False)
    assert result["frames"] == 20 and result["ik_iterations"] == 3
