"""`bench policy`'s student cases: the shipped student timed on inputs its own loop produced."""

from __future__ import annotations

import pytest

from policies.training.student_policy import SHIPPED_STUDENT
from server.bench.policy_bench import student_cases


@pytest.mark.skipif(not SHIPPED_STUDENT.exists(), reason="no shipped student")
def test_the_student_cases_time_builder_network_and_stage_separately():
    cases = student_cases(calls=5)
    assert set(cases) == {"student_observe", "student_inference", "student_stage"}
    for name, case in cases.items():
        assert case["calls"] == 5, name
        assert 0 < case["p50_us"] <= case["p99_us"] <= case["max_us"], name


def test_without_a_shipped_student_the_case_says_why(monkeypatch, tmp_path):
    import policies.training.student_policy as student_policy

    monkeypatch.setattr(student_policy, "SHIPPED_STUDENT", tmp_path / "student.onnx")
    cases = student_cases(calls=5)
    assert "does not exist" in cases["student_stage"]["skipped"]
