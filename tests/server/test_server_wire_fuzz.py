"""Fuzzed input never raises, never reaches the store unless valid, and is counted by cause."""

from __future__ import annotations

import copy
import json
import os
import random

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.io.ingest import REJECTION_CAUSES, FrameStore
from server.io.wire import encode_message
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import SyntheticOperator

# FUZZ_EXAMPLES=20000 for a long run; the default keeps the suite fast.
FUZZ = settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", "300")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow])

_OPERATOR = SyntheticOperator()
VALID = {style: json.loads(SyntheticStream(_OPERATOR, source="fz", style=style,
                                           basis=basis).payload(5))
         for style, basis in (("optitrack", "motive_yup"), ("steamvr", "steamvr"))}

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=8),
                                                                      children, max_size=6),
    max_leaves=30)


def _check_accounting(store: FrameStore, outcomes: list) -> None:
    rejected = store.rejected()
    assert set(rejected) == set(REJECTION_CAUSES)
    assert sum(rejected.values()) == sum(o is None for o in outcomes)
    assert store.accepted() == sum(o is not None for o in outcomes)


@FUZZ
@given(st.lists(st.binary(max_size=300), min_size=1, max_size=5))
def test_arbitrary_bytes_never_raise_and_are_all_counted(payloads):
    store = FrameStore()
    outcomes = [store.receive(p, i) for i, p in enumerate(payloads)]
    assert all(o is None for o in outcomes)
    _check_accounting(store, outcomes)
    assert store.sources() == []


@FUZZ
@given(json_values)
def test_arbitrary_json_never_raises(value):
    store = FrameStore()
    payload = json.dumps(value).encode()
    outcome = store.receive(payload, 0)
    assert outcome is None
    _check_accounting(store, [outcome])


@FUZZ
@given(st.sampled_from(sorted(VALID)), st.data())
def test_a_valid_message_with_one_field_replaced_by_junk_never_raises(style, data):
    msg = copy.deepcopy(VALID[style])
    # Walk to a random place in the message and put a random JSON value there.
    node = msg
    while True:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        key = data.draw(st.sampled_from(keys))
        child = node[key]
        if isinstance(child, dict | list) and child and data.draw(st.booleans()):
            node = child
            continue
        node[key] = data.draw(json_values)
        break
    store = FrameStore()
    outcome = store.receive(json.dumps(msg).encode(), 0)
    _check_accounting(store, [outcome])
    if outcome is not None:  # junk that happens to be valid (e.g. another number)
        assert np.all(np.isfinite(outcome.positions)) and np.all(np.isfinite(outcome.quats))
        np.testing.assert_allclose(np.linalg.norm(outcome.quats, axis=1), 1.0, atol=1e-9)


# Structurally valid frames that are wrong in exactly one way, and the cause each must get.
def _nan_number(msg, rng):
    body = msg["bodies"][rng.randrange(len(msg["bodies"]))]
    field = "matrix_3x4" if "matrix_3x4" in body else rng.choice(["position", "quat_xyzw"])
    target = body[field][rng.randrange(3)] if field == "matrix_3x4" else body[field]
    target[rng.randrange(len(target))] = rng.choice([float("nan"), float("inf"), -float("inf")])
    return "non_finite"


def _scale_rotation(msg, rng):
    body = msg["bodies"][rng.randrange(len(msg["bodies"]))]
    factor = rng.choice([0.5, 0.98, 1.01, 3.0])
    if "matrix_3x4" in body:
        body["matrix_3x4"] = [[v * factor if j < 3 else v for j, v in enumerate(row)]
                              for row in body["matrix_3x4"]]
    else:
        body["quat_xyzw"] = [v * factor for v in body["quat_xyzw"]]
    return "non_unit_quaternion"


def _rename_body(msg, rng):
    body = msg["bodies"][rng.randrange(len(msg["bodies"]))]
    body["role" if "role" in body else "name"] = "elbow_" + str(rng.randrange(100))
    body.pop("id", None)
    return "unknown_body"


def _drop_body(msg, rng):
    msg["bodies"].pop(rng.randrange(len(msg["bodies"])))
    return "missing_body"


def _bump_version(msg, rng):
    msg["version"] = rng.choice([0, 2, 3, 1000, -1])
    return "unknown_version"


def _wrong_type(msg, rng):
    key = rng.choice(["seq", "capture_ns", "style", "source", "bodies"])
    junk = {"style": ["x", "OptiTrack", 1], "source": ["a/b", "*", "", 1.5, None],
            "bodies": ["x", 1.5, None, {}, True, [1]]}  # [] would be missing_body
    msg[key] = rng.choice(junk.get(key, ["x", 1.5, None, [], {}, True]))
    return "malformed"


def _bad_basis(msg, rng):
    msg["basis"] = rng.choice(["yup", "unity"]) if rng.randrange(2) else [[1, 0, 0], [0, 1, 0],
                                                                          [0, 0, -1]]
    return "bad_basis"


MUTATIONS = [_nan_number, _scale_rotation, _rename_body, _drop_body, _bump_version, _wrong_type,
             _bad_basis]


@FUZZ
@given(st.sampled_from(sorted(VALID)), st.sampled_from(MUTATIONS), st.integers(0, 2**32 - 1))
def test_a_frame_wrong_in_one_way_is_rejected_for_that_cause(style, mutate, seed):
    msg = copy.deepcopy(VALID[style])
    cause = mutate(msg, random.Random(seed))
    store = FrameStore()
    good = store.receive(encode_message(VALID[style]), 0)
    assert good is not None
    assert store.receive(json.dumps(msg).encode(), 1) is None
    rejected = store.rejected()
    assert rejected[cause] == 1 and sum(rejected.values()) == 1, (cause, rejected)
    assert store.latest("fz") is good  # the bad frame never replaced the good one
    if cause != "malformed" or "source" in msg and msg["source"] == "fz":
        assert store.health(0)["fz"].rejected.get(cause) == 1


@FUZZ
@given(st.lists(st.integers(0, 50), min_size=1, max_size=40))
def test_only_increasing_sequence_numbers_are_kept(seqs):
    stream = SyntheticStream(_OPERATOR, source="fz")
    store = FrameStore(stale_after_s=10.0)
    best = -1
    for i, seq in enumerate(seqs):
        frame = store.receive(stream.payload(seq), i * 1_000_000)
        assert (frame is not None) == (seq > best)
        best = max(best, seq)
    assert store.latest("fz").seq == best
    assert store.rejected()["out_of_order"] == sum(
        seq <= max(seqs[:i], default=-1) for i, seq in enumerate(seqs))
