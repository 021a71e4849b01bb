"""Control ownership: one browser holds control, the others watch and see who does."""

from __future__ import annotations

import pytest

from console.control import ControlArbiter
from console.errors import NotInControl


def test_the_first_browser_gets_control_and_later_ones_watch():
    arbiter = ControlArbiter()
    assert arbiter.connect(3) is True
    assert arbiter.connect(4) is False
    assert arbiter.holder == 3
    arbiter.check(3)
    with pytest.raises(NotInControl, match="browser 4 holds control"):
        arbiter.check(4)


def test_take_control_moves_it_and_names_the_previous_holder():
    arbiter = ControlArbiter()
    arbiter.connect(1)
    arbiter.connect(2)
    assert arbiter.take(2) == 1
    arbiter.check(2)
    with pytest.raises(NotInControl, match="browser 3"):
        arbiter.check(1)


def test_when_the_holder_leaves_nobody_holds_control_until_someone_takes_it():
    arbiter = ControlArbiter()
    arbiter.connect(1)
    arbiter.connect(2)
    assert arbiter.disconnect(2) is False  # a watcher leaving changes nothing
    assert arbiter.holder == 1
    arbiter.connect(5)
    assert arbiter.disconnect(1) is True
    assert arbiter.holder is None  # never handed to a watcher who did not ask
    with pytest.raises(NotInControl, match="nobody holds control"):
        arbiter.check(5)
    assert arbiter.take(5) is None
    arbiter.check(5)


def test_a_programmatic_event_without_a_client_is_never_in_control():
    arbiter = ControlArbiter()
    arbiter.connect(0)
    with pytest.raises(NotInControl):
        arbiter.check(None)


def test_release_only_by_the_holder():
    arbiter = ControlArbiter()
    arbiter.connect(1)
    arbiter.connect(2)
    assert arbiter.release(2) is False and arbiter.holder == 1
    assert arbiter.release(1) is True and arbiter.holder is None


def test_everyone_sees_who_holds_control_and_only_the_holder_reads_you():
    arbiter = ControlArbiter()
    arbiter.connect(3)
    arbiter.connect(7)
    assert arbiter.describe(3) == "control: browser 4 (you) · 2 browsers watching"
    assert arbiter.describe(7) == "control: browser 4 · 2 browsers watching"
    arbiter.disconnect(3)
    assert arbiter.describe(7).startswith("control: nobody")


def test_an_exposed_server_grants_control_to_nobody_by_itself():
    arbiter = ControlArbiter(auto_grant=False)
    assert arbiter.connect(1) is False
    assert arbiter.holder is None
    assert arbiter.take(1) is None  # the console checks the token before this
    arbiter.check(1)
