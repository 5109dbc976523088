"""The start gate of a mission agent (sans-IO), by table and by property: only a fresh,
explicit start, for a vehicle on the ground with its link up, with the camera live when
the mission needs it; a refused start is never retried by itself."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from agents.mission.start import WAITING, StartGate
from fabric.messages import Status

GROUND = Status(link="ok", landed=True, armed=False, mode="GUIDED")


def status(start: str = "", agent: str = "", **kw: object) -> Status:
    fields = {"link": "ok", "landed": True, "armed": False, "mode": "GUIDED", **kw}
    return Status(mission_start=start, mission_start_agent=agent, **fields)  # type: ignore[arg-type]


def gate(**kw: object) -> StartGate:
    return StartGate("croprow-1", "croprow", **kw)  # type: ignore[arg-type]


def test_it_waits_for_the_vehicle_then_for_a_start() -> None:
    g = gate()
    assert [c.state for c in g.tick(0.0)] == ["waiting for the vehicle"]
    out = g.on_status(status(), 0.1)
    assert [(c.state, c.detail) for c in out] == [
        (WAITING, "send start_mission to this vehicle to fly the mission")
    ]
    assert not g.go
    assert g.on_status(status(), 0.2) == []  # nothing new, nothing said


def test_a_start_already_there_is_stale_and_a_new_one_flies() -> None:
    g = gate()
    out = g.on_status(status("op-7"), 0.0)
    assert out[-1].detail == "start op-7 came before this agent: stale, ignored"
    assert not g.on_status(status("op-7"), 1.0)
    assert not g.go
    out = g.on_status(status("op-8"), 2.0)
    assert (g.go, out[-1].state, out[-1].detail) == (True, "go", "start_mission op-8")


def test_a_start_named_for_another_agent_is_not_ours() -> None:
    g = gate()
    g.on_status(status(), 0.0)
    for agent in ("circle-1", "croprow-2", "circle"):
        g.on_status(status(f"s-{agent}", agent), 1.0)
        assert not g.go, agent
    for agent in ("croprow-1", "croprow", ""):
        g = gate()
        g.on_status(status(), 0.0)
        g.on_status(status("s", agent), 1.0)
        assert g.go, agent


def test_the_vehicle_agent_restarting_clears_the_start_so_the_same_id_is_new_again() -> None:
    g = gate()
    g.on_status(status("auto-1"), 0.0)  # stale
    g.on_status(status(""), 1.0)  # a new vehicle agent: no start since its boot
    g.on_status(status("auto-1"), 2.0)
    assert g.go


def test_start_now_goes_at_the_first_status() -> None:
    g = gate(start_now=True)
    out = g.on_status(status("old"), 0.0)
    assert (g.go, out[-1].detail) == (True, "--start now")


def test_it_waits_for_the_autopilot_link_before_judging_a_start() -> None:
    g = gate(start_now=True)
    g.tick(0.0)
    out = g.on_status(status("old", link="lost"), 0.0)
    assert [(c.state, c.detail) for c in out] == [
        ("waiting for the vehicle", "its autopilot link is down")
    ]
    assert g.on_status(status("old", link="lost"), 1.0) == []
    assert g.on_status(status("old"), 2.0)[-1].detail == "--start now"
    assert g.go
    g = gate()  # a start that came after the agent while the link was down counts
    g.on_status(status("old", link="lost"), 0.0)
    g.on_status(status("new", link="lost"), 1.0)
    assert g.on_status(status("new"), 2.0)[-1].detail == "start_mission new"
    g = gate()
    g.on_status(status("old", link="lost"), 0.0)
    assert "stale" in g.on_status(status("old"), 1.0)[-1].detail


def test_a_start_is_refused_unless_the_vehicle_is_on_the_ground_disarmed_with_its_link() -> None:
    for fields, why in (
        ({"landed": False, "armed": True, "mode": "RTL"}, "the vehicle is in the air (RTL)"),
        ({"armed": True}, "the vehicle is armed (GUIDED)"),
    ):
        g = gate(start_now=True)
        out = g.on_status(status(**fields), 0.0)
        assert not g.go
        assert out[-1].state == WAITING
        assert out[-1].detail.startswith(f"--start now refused: {why}"), out[-1].detail
        g.on_status(status(), 1.0)  # the vehicle is ready now: no retry by itself
        assert not g.go
        g.on_status(status("s-2"), 2.0)  # a new start is taken
        assert g.go
    g = gate()
    g.on_status(status(), 0.0)
    out = g.on_status(status("s-1", link="lost"), 1.0)  # the link dropped meanwhile
    assert out[-1].detail.startswith("start_mission s-1 refused: the vehicle's autopilot link")


def test_the_camera_must_be_live_within_camera_wait_s() -> None:
    g = gate(needs_camera=True, camera_wait_s=2.0)
    g.on_status(status(), 0.0)
    out = g.on_status(status("s-1"), 1.0)
    assert [(c.state, c.detail) for c in out] == [
        ("waiting for camera", "start_mission s-1: no frame yet")
    ]
    g.on_camera("no frame from the camera yet")
    assert g.tick(2.9) == []
    out = g.tick(3.0)
    assert not g.go
    assert out[-1].detail == ("start_mission s-1 refused: no good camera frame in 2 s (no frame "
                              "from the camera yet); not taking off")  # fmt: skip
    g.on_camera("")
    assert g.tick(4.0) == []  # the camera is back, but that start was refused
    assert not g.go
    out = g.on_status(status("s-2"), 5.0)
    assert g.go
    assert out[-1].detail == "start_mission s-2: the camera is live"


def test_a_live_camera_lets_a_start_go_at_once() -> None:
    g = gate(needs_camera=True)
    g.on_camera("")
    g.on_status(status(), 0.0)
    g.on_status(status("s"), 1.0)
    assert g.go


@given(st.lists(st.tuples(st.sampled_from(["", "a", "b"]), st.booleans(), st.booleans()),
                max_size=30), st.sampled_from(["", "a", "b"]))  # fmt: skip
def test_without_a_new_start_it_never_goes(
    samples: list[tuple[str, bool, bool]], first: str
) -> None:
    """Whatever the vehicle does, a mission_start that stays what it was at the first
    status never lets the agent go."""
    g = gate()
    g.on_status(status(first), 0.0)
    for t, (_, landed, armed) in enumerate(samples, 1):
        g.on_status(status(first, landed=landed, armed=armed), float(t))
        g.tick(float(t))
    assert not g.go


@given(st.lists(st.tuples(st.sampled_from(["", "a", "b", "c"]), st.booleans(), st.booleans(),
                          st.booleans()), max_size=30))  # fmt: skip
def test_it_goes_only_on_a_change_of_start_seen_on_the_ground(
    samples: list[tuple[str, bool, bool, bool]],
) -> None:
    g = gate()
    g.on_status(status(), 0.0)
    last = ""
    for t, (start, landed, armed, link) in enumerate(samples, 1):
        st_ = status(start, landed=landed, armed=armed, link="ok" if link else "lost")
        g.on_status(st_, float(t))
        if g.go:
            assert start not in ("", last)
            assert (landed, armed, link) == (True, False, True)
            return
        last = start
