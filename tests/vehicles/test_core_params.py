"""get_param / set_param: the vehicle core against the simulator core, fake clock."""

from __future__ import annotations

import pytest
from pairing import Pair

from fabric.authority import DEFAULT_AGENT_COMMANDS
from vehicles import mavlink as mav
from vehicles.agent.commands.params import PARAM_TRIES


def ready() -> Pair:
    pair = Pair()
    assert pair.run_until(lambda: pair.core.model.link_up, 5.0)
    return pair


def test_get_param_names_value_and_type() -> None:
    pair = ready()
    ack = pair.command("get_param", {"name": "RTL_ALT_M"})
    assert (ack.status, ack.result) == ("done", {"name": "RTL_ALT_M", "value": 15.0,
                                                 "type": "REAL32"})  # fmt: skip
    ack = pair.command("get_param", {"name": "FRAME_CLASS"})
    assert ack.result == {"name": "FRAME_CLASS", "value": 1, "type": "INT8"}


def test_set_param_is_done_on_the_echo_and_changes_the_sim() -> None:
    pair = ready()
    ack = pair.command("set_param", {"name": "RTL_ALT_M", "value": 27.5})
    assert (ack.status, ack.result) == ("done", {"name": "RTL_ALT_M", "value": 27.5,
                                                 "type": "REAL32"})  # fmt: skip
    assert pair.sim.cfg.rtl_alt_m == 27.5
    sets = [m for m in pair.to_autopilot if m.get_type() == "PARAM_SET"]
    assert [(mav.text_of(m.param_id), m.param_type) for m in sets] == [("RTL_ALT_M", 9)]


def test_a_value_the_autopilot_does_not_keep_fails_with_what_it_kept() -> None:
    pair = ready()
    ack = pair.command("set_param", {"name": "DISARM_DELAY", "value": 300})
    assert ack.status == "failed"
    assert "stored DISARM_DELAY = 127, not 300 (the parameter is INT8)" in ack.detail


def test_unknown_names_fail_after_the_retries() -> None:
    pair = ready()
    for name in ("get_param", "set_param"):
        args = {"name": "NO_SUCH_PARAM"} | ({"value": 1.0} if name == "set_param" else {})
        ack = pair.command(name, args)
        assert ack.status == "failed"
        assert "no PARAM_VALUE for NO_SUCH_PARAM after 3 requests" in ack.detail
    reads = [m for m in pair.to_autopilot if m.get_type() == "PARAM_REQUEST_READ"]
    assert len(reads) == 2 * PARAM_TRIES
    assert not [m for m in pair.to_autopilot if m.get_type() == "PARAM_SET"]


@pytest.mark.parametrize(
    "args",
    [{"name": "rtl_alt_m"}, {"name": "A_NAME_OF_17_CHAR"}, {"name": ""}, {"name": "RTL-ALT"},
     {"name": "RTL_ALT_M", "value": 1.0}],
)  # fmt: skip
def test_get_param_names_are_validated(args: dict[str, object]) -> None:
    pair = ready()
    ack = pair.command("get_param", args)
    assert ack.status == "rejected"
    assert "$.args" in ack.detail


def test_set_param_needs_a_finite_value() -> None:
    pair = ready()
    for bad in ({"name": "RTL_ALT_M"}, {"name": "RTL_ALT_M", "value": "high"},
                {"name": "RTL_ALT_M", "value": 1e39}):  # fmt: skip
        ack = pair.command("set_param", bad)
        assert ack.status == "rejected", bad


def test_agents_do_not_get_set_param_by_default() -> None:
    assert "set_param" not in DEFAULT_AGENT_COMMANDS
