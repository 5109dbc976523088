"""NDVI from the simulator's red band, end to end: `uav sim` publishes rgb, red and nir; `uav
agent ndvi --index ndvi --red-source zenoh:uav/1/camera/red` pairs each NIR frame with the
red frame of its capture; its readings match the ground truth (issue #6: MAE <= 0.0055).
The vehicle refuses the agent's spray commands (its access policy): the agent says so on its
state topic and keeps recording."""

from __future__ import annotations

from pathlib import Path

import pytest
from rig import VID, Rig

from agents.demo import metrics as dm
from agents.demo.report import TARGETS, ndvi_errors
from fabric import keys
from fabric.messages import NdviReading
from vehicles.sim.fieldmodel import parse_field
from vehicles.sim.render import Renderer

pytestmark = pytest.mark.integration


def test_ndvi_from_the_red_band_matches_the_truth(rig: Rig, tmp_path: Path) -> None:
    rig.sim()  # the default field; every camera
    rig.vehicle('[access.commands]\n"ndvi-1" = ["log"]\n')  # no spray for the agent
    rig.link_up()
    readings = rig.data("ndvi", "reading", NdviReading)
    state = rig.data("ndvi", "state")
    agent = rig.start("agent", "ndvi", "--vehicle", VID, "--index", "ndvi", "--until-landed",
                      "--red-source", f"zenoh:{keys.camera(VID, 'red')}",
                      "--db", str(tmp_path / "ndvi.db"))  # fmt: skip
    agent.wait_for("ready.*red band.*index ndvi", 30)
    for name, args in (("takeoff", {"alt_m": 2.0}), ("set_speed", {"ground_m_s": 2.0}),
                       ("move_by", {"forward_m": 8.0}), ("land", {})):  # fmt: skip
        ack = rig.client.send(VID, name, args).wait(60)
        assert ack.status == "done", (name, ack)
    assert agent.popen.wait(30) == 0  # it stops by itself once landed
    refused = state.wait(lambda s: s.state == "spray-refused", 5, "spray refused")
    assert refused.detail == "spray rejected: source 'ndvi-1' may not send 'spray'"
    line = agent.wait_for(r"stopped after .*: (\d+) readings \((\d+) frames unpaired, "
                          r"0 unusable, 0 bad\)")  # fmt: skip
    recorded, unpaired = int(line.group(1)), int(line.group(2))
    assert unpaired <= recorded // 20, line.string  # a pair is rarely lost
    path = [dm.Sample(p.time_boot_s, p.north_m, p.east_m, p.alt_rel_m, p.heading_deg, "")
            for p in rig.position.items]  # fmt: skip
    got = [r for r in readings.items if r is not None]
    assert all(r.index == "ndvi" for r in got)
    errors = ndvi_errors(got, path, Renderer(parse_field({})))
    assert len(errors) >= 30  # airborne readings over 8 m of rows
    mae = sum(errors) / len(errors)
    print(f"NDVI (red band) MAE {mae:.5f} over {len(errors)} readings, {unpaired} unpaired")
    assert mae <= TARGETS["ndvi_mae"]
