"""The `fleet` pytest fixture (vehicles/testing.py) with both backends, as users write it."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from support import ROOT

from vehicles.geo import latlon_to_offset
from vehicles.testing import ENV_BACKEND, ENV_BINARY, FleetFactory

pytestmark = pytest.mark.integration


@pytest.fixture
def sitl_configured(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch,
                    standin: Path) -> None:  # fmt: skip
    """The SITL binary the run was given, else the stand-in, configured as a user would."""
    if not (request.config.getoption("sitl_binary") or os.environ.get(ENV_BINARY)):
        monkeypatch.setenv(ENV_BINARY, str(standin))


@pytest.mark.parametrize("backend", ["sim", "sitl"])
def test_a_test_flies_a_vehicle_in_a_few_lines(
    fleet: FleetFactory, backend: str, sitl_configured: None
) -> None:
    f = fleet(1, backend=backend)
    (vid,) = f.ids
    for name, args in (("arm", None), ("takeoff", {"alt_m": 3}), ("land", None)):
        ack = f.client.send(vid, name, args).wait(90)
        assert ack.status == "done", f"{name}: {ack.detail}"
    state = f.client.state(vid)
    assert state.status.landed
    assert state.position.alt_rel_m < 0.5


def test_a_fleet_has_its_ids_homes_and_agent_config(fleet: FleetFactory) -> None:
    f = fleet(2, spacing_m=8.0, vehicle_config={"safety": {"ceiling_m": 4.0}})
    assert f.ids == ["1", "2"]
    assert [v.sysid for v in f.vehicles] == [1, 2]
    states = f.client.states("*", timeout_s=5.0)
    one, two = states["1"].home, states["2"].home
    north, east = latlon_to_offset(one.lat_deg, one.lon_deg, two.lat_deg, two.lon_deg)
    assert north == pytest.approx(0.0, abs=0.05)
    assert east == pytest.approx(8.0, abs=0.05)
    ack = f.client.send("2", "takeoff", {"alt_m": 10}).wait(30)
    assert ack.status == "rejected"  # the agents run with the given config
    assert "ceiling" in ack.detail


USERS_TEST = """
def test_take_off_and_land(fleet):
    f = fleet(1)
    for name, args in (("arm", None), ("takeoff", {"alt_m": 2}), ("land", None)):
        assert f.client.send("1", name, args).wait(60).status == "done"


def test_with_real_sitl(fleet):
    f = fleet(2, backend="sitl")  # skipped: no SITL binary configured
"""


def test_the_plugin_serves_a_users_own_test_folder(tmp_path: Path) -> None:
    (tmp_path / "test_mine.py").write_text(textwrap.dedent(USERS_TEST))
    env = {k: v for k, v in os.environ.items() if k not in (ENV_BINARY, ENV_BACKEND)}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                          str(tmp_path)], capture_output=True, text=True, cwd=tmp_path,
                         env=env, timeout=180, check=False)  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "1 passed, 1 skipped" in run.stdout
    assert "no SITL binary: give --sitl-binary PATH or set UAV_SITL_BINARY" in run.stdout


def test_loading_the_plugin_costs_nothing() -> None:
    code = ("import sys, vehicles.testing; print(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('zenoh', 'fabric', 'msgspec', 'numpy', 'cv2', 'pymavlink') "
            "or m.startswith('vehicles.sitl')))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=60, check=True)  # fmt: skip
    assert out.stdout.strip() == "[]"
