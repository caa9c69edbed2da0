"""The launcher's scheduling steps as plain functions (no process started: the unit tier)."""

import os

import pytest

from snake_energy import launcher


class FakeAutogroup:
    """/proc/self/autogroup that refuses ``busy`` writes with EAGAIN first, as the kernel does to an
    unprivileged change within 100 ms of another."""

    def __init__(self, busy: int = 0, error: type[OSError] | None = None) -> None:
        self.busy, self.error, self.written = busy, error, []

    def write_text(self, text: str) -> int:
        if self.error is not None:
            raise self.error("no autogroups here")
        if self.busy:
            self.busy -= 1
            raise BlockingIOError(11, "Resource temporarily unavailable")
        self.written.append(text)
        return len(text)


@pytest.fixture
def niceness(monkeypatch):
    """This process's nice value, faked: raising the real one could not be undone."""
    state = {"nice": 3}

    def nice(increment: int) -> int:
        state["nice"] += increment
        return state["nice"]

    monkeypatch.setattr(os, "nice", nice)
    monkeypatch.setattr(os, "getpriority", lambda which, who: state["nice"])
    monkeypatch.setattr(launcher, "AUTOGROUP_RETRY", 0.0)
    return state


def test_lower_priority_raises_the_nice_value_and_the_session_groups_to_match(niceness):
    group = FakeAutogroup()
    launcher.lower_priority(10, group)
    assert niceness["nice"] == 13 and group.written == ["13"]


def test_lower_priority_waits_out_the_kernels_rate_limit(niceness):
    group = FakeAutogroup(busy=3)
    launcher.lower_priority(10, group)
    assert group.written == ["13"] and group.busy == 0
    stubborn = FakeAutogroup(busy=100)
    launcher.lower_priority(1, stubborn, attempts=4)  # gives up without an error: the nice value holds
    assert stubborn.written == [] and stubborn.busy == 96 and niceness["nice"] == 14


@pytest.mark.parametrize("error", [FileNotFoundError, PermissionError])
def test_lower_priority_without_autogroups_keeps_the_nice_value_alone(niceness, error):
    launcher.lower_priority(5, FakeAutogroup(error=error))
    assert niceness["nice"] == 8


def test_lower_priority_zero_changes_nothing(niceness):
    group = FakeAutogroup()
    launcher.lower_priority(0, group)
    assert niceness["nice"] == 3 and group.written == []


def test_only_the_watchers_yield():
    assert set(launcher.BACKGROUND_NODES) == {"recorder", "energy_monitor"}
    assert not set(launcher.BACKGROUND_NODES) & set(launcher.LOOP_NODES)
