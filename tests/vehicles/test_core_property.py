"""The vehicle core under random valid traffic from several sources, paired with the sim:
whatever happens, one motion flow at a time and one life per command."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pairing import Pair, check_lives

COMMANDS: list[tuple[str, dict[str, Any]]] = [
    ("arm", {}),
    ("takeoff", {"alt_m": 3.0}),
    ("move_by", {"forward_m": 2.0}),
    ("move_by", {"right_m": -1.5, "yaw_deg": 30.0}),
    ("set_velocity", {"north_m_s": 1.0}),
    ("hold", {}),
    ("set_yaw", {"heading_deg": 45.0, "relative": True}),
    ("set_speed", {"ground_m_s": 3.0}),
    ("gimbal", {"pitch_deg": -30.0}),
    ("spray", {"on": True, "rate": 0.5}),
    ("get_position", {}),
    ("land", {}),
    ("rtl", {}),
]
SOURCES = {"a": 0, "b": 5, "operator": 9}


@dataclass(frozen=True)
class Send:
    source: str
    command: int
    dt: float
    ttl: float | None


@dataclass(frozen=True)
class Gone:
    source: str
    dt: float


@dataclass(frozen=True)
class Link:
    up: bool
    dt: float


dts = st.sampled_from([0.0, 0.1, 0.5, 1.0, 3.0])
ops = st.one_of(
    st.builds(
        Send,
        st.sampled_from(list(SOURCES)),
        st.integers(0, len(COMMANDS) - 1),
        dts,
        st.none() | st.sampled_from([0.5, 5.0]),
    ),
    st.builds(Gone, st.sampled_from(list(SOURCES)), dts),
    st.builds(Link, st.booleans(), dts),
)


def motion_flows(pair: Pair) -> list[str]:
    running = pair.core.executor.running
    return [s for (s, i), _ in pair.core.flows.items()
            if s in running and running[s].id == i and running[s].motion]  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(st.lists(ops, max_size=14))
def test_random_traffic_keeps_one_motion_flow_and_one_life_per_command(steps: list[Any]) -> None:
    pair = Pair(dt=0.05)
    pair.run(4.0)
    for op in steps:
        end = pair.t + op.dt
        while pair.t < end:
            pair.step()
            assert len(motion_flows(pair)) <= 1, motion_flows(pair)
        if isinstance(op, Send):
            name, args = COMMANDS[op.command]
            pair.send(name, args, source=op.source, priority=SOURCES[op.source], ttl_s=op.ttl)
        elif isinstance(op, Gone):
            pair._effects(pair.core.handle_agent(op.source, False, pair.t))
        else:
            pair.link_up = op.up
        assert len(motion_flows(pair)) <= 1, motion_flows(pair)
        check_lives(pair, final=False)
    pair.link_up = True
    pair.run(1.0)
    pair.link_up = False
    pair._effects(pair.core.handle_link_down(pair.t))
    check_lives(pair, final=True)
    assert pair.core.flows == {}
