"""``discovery.snapshot`` asks again when a liveliness query came back empty at once.

A client session that has just connected can get such an answer before the router has
told it of the tokens (eclipse-zenoh 1.10, about one query in 15 under load; the real path
is in test_fabric_integration.py). The session here is a stand-in that answers from a
script, so the retry itself can be checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest

from fabric import discovery, keys


@dataclass
class _Sample:
    key_expr: str


@dataclass
class _Reply:
    ok: _Sample | None


class _Liveliness:
    def __init__(self, answers: dict[str, list[list[str]]]) -> None:
        self.answers = answers
        self.asked: list[str] = []

    def get(self, selector: str, timeout: float) -> list[_Reply]:
        self.asked.append(selector)
        script = self.answers[selector]
        keys_now = script.pop(0) if len(script) > 1 else script[0]
        return [_Reply(_Sample(k)) for k in keys_now]


class _Session:
    def __init__(self, answers: dict[str, list[list[str]]]) -> None:
        self.live = _Liveliness(answers)

    def liveliness(self) -> _Liveliness:
        return self.live


def _session(vehicles: list[list[str]], agents: list[list[str]]) -> Any:
    return _Session({keys.vehicle_alive(): vehicles, keys.agent_alive(): agents})


@pytest.fixture(autouse=True)
def clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """A clock that moves only when snapshot sleeps: every scripted answer comes at once,
    however loaded the machine."""
    now = [0.0]

    def sleep(s: float) -> None:
        now[0] += s

    monkeypatch.setattr(discovery, "_clock", lambda: now[0])
    monkeypatch.setattr(discovery, "_sleep", sleep)


def test_an_instant_empty_answer_is_asked_again() -> None:
    s = _session([[], [], [keys.vehicle_alive("3")]], [[keys.agent_alive("ndvi-3")]])
    assert discovery.snapshot(s, 2.0) == (["3"], ["ndvi-3"])
    assert s.live.asked.count(keys.vehicle_alive()) == 3


def test_nothing_online_is_an_empty_answer_after_the_retries() -> None:
    s = _session([[]], [[]])
    assert discovery.snapshot(s, 2.0) == ([], [])
    assert s.live.asked.count(keys.vehicle_alive()) == discovery.EMPTY_RETRIES + 1


def test_a_found_token_is_not_asked_again() -> None:
    s = _session([[keys.vehicle_alive("1"), keys.vehicle_alive("2")]], [[]])
    assert discovery.snapshot(s, 2.0)[0] == ["1", "2"]
    assert s.live.asked.count(keys.vehicle_alive()) == 1


def test_a_vehicle_not_online_is_named_with_those_that_are() -> None:
    s = _session([[keys.vehicle_alive("1"), keys.vehicle_alive("2")]], [[]])
    assert discovery.require_online(s, "2") == ["1", "2"]
    with pytest.raises(
        discovery.NotOnlineError, match=r"^vehicle 9 is not online \(online: 1, 2\)$"
    ):
        discovery.require_online(s, "9")
    with pytest.raises(discovery.NotOnlineError, match=r"^no vehicle online$"):
        discovery.require_online(_session([[]], [[]]), keys.ALL)


def test_a_peer_looks_once_more_for_a_vehicle_it_has_not_met_yet() -> None:
    late = _session([[keys.vehicle_alive("1")], [keys.vehicle_alive("1"), keys.vehicle_alive("2")]],
                    [[]])  # fmt: skip
    assert discovery.require_online(late, "2", settle_s=0.5) == ["1", "2"]
    with pytest.raises(discovery.NotOnlineError, match=r"\(online: 1\)$"):
        discovery.require_online(_session([[keys.vehicle_alive("1")]], [[]]), "2")
