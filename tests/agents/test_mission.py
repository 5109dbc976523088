"""The crop-row mission core, by table: the thesis sequence and its safe states."""

from __future__ import annotations

import pytest

from agents.mission.croprow import CropRowMission, Guidance, MissionConfig, Send, StateChange

ROW = Guidance(lateral_offset_m=0.1, heading_error_deg=-2.0)


def sends(effects: list[object]) -> list[Send]:
    return [e for e in effects if isinstance(e, Send)]


def states(effects: list[object]) -> list[str]:
    return [e.state for e in effects if isinstance(e, StateChange)]


def coast(m: CropRowMission, t: float, frames: int) -> tuple[list[object], float]:
    """``frames`` frames without a row while the vehicle moves on 0.3 m each."""
    out: list[object] = []
    north = m._position[0]
    for _ in range(frames):
        t += 0.1
        north += 0.3
        m.on_position(north, m._position[1])
        out += m.on_frame(None, t)
    return out, t


def ack_step(
    m: CropRowMission, effects: list[object], now: float, status: str = "done"
) -> list[object]:
    step = next(s for s in sends(effects) if s.tag.startswith("step"))
    return m.on_ack(step.tag, status, "", now)


def test_thesis_sequence_two_rows_then_rtl() -> None:
    m = CropRowMission(MissionConfig(rows=2, confirm_frames=2, overshoot_m=0.6))
    out = m.start(0.0)
    assert [(s.name, s.args) for s in sends(out)] == [("takeoff", {"alt_m": 2.0})]
    out = ack_step(m, out, 1.0)
    assert states(out) == ["search"]
    t = 1.0
    for _ in range(2):  # rows appear: follow
        t += 0.1
        out = m.on_frame(ROW, t)
    assert m.state == "follow"
    sp = sends(out)[-1]
    assert sp.name == "set_velocity"
    assert sp.args["north_m_s"] == 2.0
    assert sp.args["east_m_s"] > 0  # row to the right: move right
    assert sp.args["yaw_rate_deg_s"] < 0  # row turns left
    out, t = coast(m, t, 12)  # the row ends
    assert m.state == "overshoot"
    out = ack_step(m, out, t)
    assert m.state == "shift"
    assert sends(out)[0].args == {"right_m": 0.75, "tolerance_m": 0.08}
    out = ack_step(m, out, t)
    assert m.state == "turn"
    assert sends(out)[0].args["heading_deg"] == 180.0
    out = ack_step(m, out, t)
    assert m.state == "search"
    for _ in range(3):
        t += 0.1
        m.on_frame(ROW, t)
    out, t = coast(m, t, 12)
    out = ack_step(m, out, t)  # overshoot done after row 2: all rows done
    assert m.state == "rtl"
    assert m.counters.rows_followed == 2
    out = ack_step(m, out, t)
    m.on_status(landed=True, armed=False)
    assert m.state == "done"


def test_second_shift_goes_the_other_way() -> None:
    m = CropRowMission(MissionConfig(confirm_frames=1, overshoot_m=0.6))
    out = ack_step(m, m.start(0.0), 0.0)
    shifts = []
    t = 0.0
    for _ in range(2):
        t += 0.1
        m.on_frame(ROW, t)
        out, t = coast(m, t, 12)
        out = ack_step(m, out, t)  # overshoot
        shifts.append(sends(out)[0].args["right_m"])
        out = ack_step(m, ack_step(m, out, t), t)  # shift, turn
    assert shifts == [0.75, -0.75]


def test_failed_search_ends_the_field() -> None:
    m = CropRowMission(MissionConfig(search_distance_m=2.0))
    ack_step(m, m.start(0.0), 0.0)
    m.on_position(0.0, 0.0)
    m.on_frame(None, 0.1)
    m.on_position(2.5, 0.0)
    out = m.on_frame(None, 0.2)
    assert m.state == "rtl"
    assert sends(out)[-1].name == "rtl"
    assert m.counters.failed_searches == 1


def test_camera_stall_holds_resumes_then_rtl() -> None:
    m = CropRowMission(MissionConfig(confirm_frames=1, camera_timeout_s=1.0, hold_timeout_s=5.0))
    ack_step(m, m.start(0.0), 0.0)
    m.on_frame(ROW, 0.1)
    out = m.tick(1.5)
    assert m.state == "hold"
    assert [s.name for s in sends(out)] == ["hold"]
    m.on_frame(ROW, 1.6)
    assert m.state == "follow"  # frames are back
    m.tick(3.0)
    assert m.state == "hold"
    out = m.tick(9.0)
    assert m.state == "rtl"


def test_rejected_setpoints_hold_and_step_failure_holds() -> None:
    m = CropRowMission(MissionConfig(confirm_frames=1, max_rejected=3))
    ack_step(m, m.start(0.0), 0.0)
    for i in range(3):
        out = m.on_frame(ROW, 0.1 * (i + 1))
        m.on_ack(sends(out)[-1].tag, "rejected", "motion control is held by operator", 0.1)
    assert m.state == "hold"
    m.on_frame(ROW, 1.0)
    assert m.state == "hold"  # not a camera hold: frames do not resume it
    m2 = CropRowMission()
    out = m2.start(0.0)
    ack_step(m2, out, 0.5, status="failed")
    assert m2.state == "hold"


def test_vehicle_agent_disappearing_holds_then_rtl_on_return() -> None:
    m = CropRowMission(MissionConfig(confirm_frames=1))
    ack_step(m, m.start(0.0), 0.0)
    m.on_frame(ROW, 0.1)
    out = m.on_vehicle(False, 0.2)
    assert m.state == "hold"
    assert sends(out) == []  # nobody to send to
    out = m.on_vehicle(True, 3.0)
    assert m.state == "rtl"


def test_without_overshoot_it_brakes_shifts_and_turns_to_the_reverse_heading() -> None:
    m = CropRowMission(MissionConfig(confirm_frames=1, overshoot_m=0.0))
    ack_step(m, m.start(0.0), 0.0)
    m.on_position(0.0, 0.0, 1.5, heading_deg=3.0)
    out = m.on_frame(ROW, 0.1)  # the row runs at 3 - 2 = 1 deg
    assert sends(out)[-1].args["down_m_s"] < 0  # below 2 m: climb back
    m.on_position(1.0, 0.0, 2.0, heading_deg=3.0)
    out, _ = coast(m, 0.2, 11)
    assert m.state == "overshoot"  # braking first
    assert [s.name for s in sends(out) if s.tag.startswith("step")] == ["hold"]
    out = ack_step(m, out, 1.0)
    shift = sends(out)[0]  # absolute: one spacing right of the row, 1 m past its last sighting
    assert shift.name == "set_position"
    assert m._position[0] > 3.0  # the vehicle coasted on past the row end
    assert shift.args["north_m"] == pytest.approx(1.0, abs=0.02)  # the row was seen at 0
    assert shift.args["east_m"] == pytest.approx(0.1 + 0.75 + 0.01745, abs=0.005)  # at 1 deg
    assert shift.args["tolerance_m"] == 0.08
    out = ack_step(m, out, 1.5)
    assert sends(out)[0].args == {"heading_deg": 181.0, "relative": False, "rate_deg_s": 60.0}


def searching(heading: float = 0.0, position: tuple[float, float] = (0.0, 0.0)) -> CropRowMission:
    """A mission searching for its first row from ``position``, facing ``heading``."""
    m = CropRowMission(MissionConfig(confirm_frames=2))
    m.on_position(*position, 2.0, heading)
    ack_step(m, m.start(0.0), 0.0)
    assert m.state == "search"
    return m


def test_search_confirms_a_row_only_once_it_reaches_down_the_image() -> None:
    m = searching()
    far_ends = Guidance(0.0, 0.0, 0.5, support=0.3)  # only the far ends of the rows
    for i in range(5):
        m.on_frame(far_ends, 0.1 * (i + 1))
    assert m.state == "search"
    in_view = Guidance(0.0, 0.0, 0.5, support=0.7)
    m.on_frame(in_view, 0.6)
    m.on_frame(in_view, 0.7)
    assert m.state == "follow"


def next_row_search() -> tuple[CropRowMission, float, float]:
    """A mission that followed a row north 0.1 m right of x = 0 (east 0.1) to north 4,
    shifted one spacing right to 1 m past that, turned, and now searches southwards for the
    next row at east 0.85 (the vehicle placed there); returns it, the time and its north."""
    m = searching()
    t, north = 0.0, 0.0
    for _ in range(20):
        t += 0.1
        north += 0.2
        m.on_position(north, 0.0, 2.0, 0.0)
        m.on_frame(Guidance(0.1, 0.0, 0.5), t)
    out, t = coast(m, t, 12)  # the row ends: 3.6 m on, braking
    out = ack_step(m, out, t)
    shift = sends(out)[0]
    assert shift.name == "set_position"
    assert (shift.args["north_m"], shift.args["east_m"]) == pytest.approx((5.0, 0.85))
    out = ack_step(m, out, t)  # shifted back to 1 m past where the row was last seen
    assert sends(out)[0].args["heading_deg"] == pytest.approx(180.0, abs=0.1)
    m.on_position(5.0, 0.85, 2.0, 180.0)
    ack_step(m, out, t)
    assert m.state == "search"
    return m, t, 5.0


def test_search_ignores_a_row_nearer_the_neighbour_than_its_line() -> None:
    m, t, north = next_row_search()
    neighbour = Guidance(0.5, 0.0, 0.5)  # 0.5 m off the line: past half a spacing
    for _ in range(5):
        t += 0.1
        m.on_frame(neighbour, t)
    assert m.state == "search"
    m.on_position(north - 0.3, 0.95, 2.0, 180.0)  # drifted 0.1 m east: the row is right
    m.on_frame(Guidance(0.1, 0.0, 0.5), t + 0.1)
    m.on_frame(Guidance(0.1, 0.0, 0.5), t + 0.2)
    assert m.state == "follow"


def test_first_search_takes_the_row_nearest_the_centre_wherever_it_is() -> None:
    m = searching()  # where the first row lies beside the vehicle is not known
    m.on_frame(Guidance(0.5, 0.0, 0.5), 0.1)
    m.on_frame(Guidance(0.5, 0.0, 0.5), 0.2)
    assert m.state == "follow"


def test_known_row_heading_turns_to_it_after_take_off() -> None:
    m = CropRowMission(MissionConfig(row_heading_deg=-110.0))
    m.on_position(0.0, 0.0, 0.0, 0.0)
    out = ack_step(m, m.start(0.0), 1.0)
    assert m.state == "turn"
    assert sends(out)[0].args == {"heading_deg": 250.0, "relative": False, "rate_deg_s": 60.0}
    m.on_position(0.0, 0.0, 2.0, 250.0)
    ack_step(m, out, 3.0)
    assert m.state == "search"
    sp = sends(m.on_frame(None, 3.1))[-1].args
    assert sp["north_m_s"] == pytest.approx(0.6)  # along the rows' heading: body-forward
    assert sp["yaw_rate_deg_s"] == 0.0
    out = m.on_frame(Guidance(0.0, 0.0, 0.5), 3.2)
    m.on_frame(Guidance(0.0, 0.0, 0.5), 3.3)
    assert m.state == "follow"
    assert m._shift_sign == 1.0  # the first turn is no row change: the serpentine starts right


def test_search_flies_along_its_line_and_back_onto_it() -> None:
    m = searching(heading=0.0)
    m.on_position(1.0, 0.2, 2.0, 3.0)  # 0.2 m right of the line, turned 3 deg right
    sp = sends(m.on_frame(None, 0.1))[-1].args
    assert sp["frame"] == "body"
    assert sp["east_m_s"] < 0  # back left onto the line
    assert sp["yaw_rate_deg_s"] < 0  # and the heading back to the line's
    assert sp["north_m_s"] == pytest.approx(0.6, abs=0.05)  # on along it at search speed


def test_low_support_in_follow_coasts_to_the_row_end() -> None:
    m = searching()
    m.on_frame(ROW, 0.1)
    m.on_frame(ROW, 0.2)
    assert m.state == "follow"
    stub = Guidance(0.4, 10.0, 0.5, support=0.1)  # the row's last plants: steers nothing
    t, north = 0.2, 0.0
    for _ in range(12):
        t += 0.1
        north += 0.3
        m.on_position(north, 0.0, 2.0, 0.0)
        out = m.on_frame(stub, t)
        if m.state == "follow":
            sp = sends(out)[-1].args
            assert (sp["east_m_s"], sp["yaw_rate_deg_s"]) == (0.0, 0.0)
    assert m.state == "overshoot"
    assert m.counters.rows_followed == 1


def test_next_search_line_runs_through_the_shift_target_reversed() -> None:
    m, t, north = next_row_search()
    m.on_position(north, 0.9, 2.0, 180.0)  # 5 cm east of the line, facing south
    sp = sends(m.on_frame(None, t + 0.1))[-1].args
    assert sp["east_m_s"] > 0  # the line is to its right (west): back onto it
    assert sp["north_m_s"] == pytest.approx(0.6, abs=0.01)


def test_camera_hold_gives_the_cameras_reason() -> None:
    m = searching()
    m.on_camera("3 bad frames so far, last: the JPEG does not decode")
    out = m.tick(1.5)
    assert states(out) == ["hold"]
    assert m.state == "hold"
    detail = next(e.detail for e in out if isinstance(e, StateChange))
    assert (
        detail
        == "no usable camera frame for 1 s: 3 bad frames so far, last: the JPEG does not decode"
    )


def test_refused_rtl_is_asked_again_after_a_hold_not_at_once() -> None:
    m = CropRowMission(MissionConfig(hold_timeout_s=5.0))
    ack_step(m, m.start(0.0), 0.0)
    m.on_frame(ROW, 0.1)
    out = m.tick(1.5)  # camera silent: hold
    out = m.tick(7.0)  # held too long: RTL
    rtl = sends(out)[-1]
    assert rtl.name == "rtl"
    m.on_ack(rtl.tag, "rejected", "motion control is held by operator", 7.1)
    assert m.state == "hold"
    assert sends(m.tick(7.2)) == []  # no retry storm
    assert sends(m.tick(11.0)) == []
    again = sends(m.tick(12.2))
    assert [s.name for s in again] == ["rtl"]


def test_a_row_lost_well_short_of_the_others_is_coasted_further() -> None:
    """After a 10 m row, a row out of sight 4 m after its start is a faint stretch, not its
    end (``lost_early_m``); out of sight once it is as long as the others, it has ended."""
    m, t, north = next_row_search()  # the first row: 4 m long
    m._row_lengths = [10.0]  # as if the rows before were 10 m long
    t += 0.1
    m.on_frame(Guidance(0.0, 0.0, 0.5), t)
    m.on_frame(Guidance(0.0, 0.0, 0.5), t + 0.1)
    assert m.state == "follow"
    t += 0.1
    for _ in range(20):  # 4 m along the row, south
        t += 0.1
        north -= 0.2
        m.on_position(north, 0.85, 2.0, 180.0)
        m.on_frame(Guidance(0.0, 0.0, 0.5), t)
    for _ in range(20):  # 6 m out of sight: more than lost_row_m, less than lost_early_m
        t += 0.1
        north -= 0.3
        m.on_position(north, 0.85, 2.0, 180.0)
        m.on_frame(None, t)
    assert m.state == "follow"
    for _ in range(10):  # seen again, now 10 m long in all, then lost for good
        t += 0.1
        north -= 0.3
        m.on_position(north, 0.85, 2.0, 180.0)
        m.on_frame(Guidance(0.0, 0.0, 0.5), t)
    for _ in range(11):
        t += 0.1
        north -= 0.3
        m.on_position(north, 0.85, 2.0, 180.0)
        m.on_frame(None, t)
    assert m.state == "overshoot"
    assert m._row_lengths[-1] == pytest.approx(4.0 + 6.0 + 3.0, abs=0.35)


def _flown_to(phase: str) -> CropRowMission:
    """A mission driven to ``phase`` (a fresh one for "idle")."""
    m = CropRowMission(MissionConfig(confirm_frames=1, overshoot_m=0.6, camera_timeout_s=1.0))
    if phase == "idle":
        return m
    reach = {"hold": "follow", "rtl": "takeoff", "done": "takeoff"}.get(phase, phase)
    out, t = m.start(0.0), 0.0
    for step in ("search", "follow", "overshoot", "shift", "turn"):
        if m.state == reach:
            break
        if step == "follow":
            m.on_frame(ROW, t + 0.1)
        elif step == "overshoot":
            out, t = coast(m, t + 0.1, 12)
        else:
            out = ack_step(m, out, t)
    if phase == "hold":
        m.tick(5.0)  # no frame for longer than the camera timeout
    elif phase in ("rtl", "done"):
        out = m.stop("test")
        if phase == "done":
            m.on_ack(sends(out)[0].tag, "done", "", 1.0)
            m.on_status(landed=True, armed=False)
    assert m.state == phase
    return m


@pytest.mark.parametrize("phase", ["takeoff", "search", "follow", "overshoot", "shift", "turn",
                                   "hold"])  # fmt: skip
def test_stopping_in_flight_hands_over_with_rtl_from_every_state(phase: str) -> None:
    m = _flown_to(phase)
    out = m.stop("SIGTERM")
    assert [(s.name, s.args) for s in sends(out)] == [("rtl", {})]
    assert states(out) == ["rtl"]
    change = next(e for e in out if isinstance(e, StateChange))
    assert change.detail == "stopping (SIGTERM): handing over with RTL"


@pytest.mark.parametrize("phase", ["idle", "rtl", "done"])
def test_stopping_sends_nothing_before_the_start_after_the_end_or_in_its_own_rtl(
    phase: str,
) -> None:
    m = _flown_to(phase)
    assert m.stop("SIGTERM") == []
    assert m.state == phase
