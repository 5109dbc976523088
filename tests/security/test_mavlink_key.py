"""`uav certs mavlink-key`, and the key as `uav vehicle` and `uav sim` read it."""

from __future__ import annotations

import hashlib
import stat
import subprocess
from pathlib import Path

import pytest
from support import ROOT, UAV, run_uav

from fabric import signing
from vehicles.agent import config as vconfig
from vehicles.agent import mavsigning


def test_certs_makes_an_owner_only_key_and_keeps_an_existing_one(tmp_path: Path) -> None:
    out = tmp_path / "mavlink.key"
    done = run_uav("certs", "mavlink-key", str(out))
    assert done.returncode == 0, done.stderr
    key = signing.read_key(out)
    assert len(key) == 32
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    again = run_uav("certs", "mavlink-key", str(out))
    assert again.returncode == 2
    assert (
        again.stderr.strip()
        == f"uav: error: {out} exists: remove it first to make a new MAVLink key"
    )
    assert signing.read_key(out) == key


def test_a_passphrase_key_is_the_ground_stations_sha256_of_it(tmp_path: Path) -> None:
    out = tmp_path / "mavlink.key"
    done = subprocess.run([*UAV, "certs", "mavlink-key", "--from-passphrase", str(out)],
                          input="correct horse\n", capture_output=True, text=True, cwd=ROOT,
                          timeout=60, check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert signing.read_key(out) == hashlib.sha256(b"correct horse").digest()  # MAVProxy's


def test_vehicle_config_reads_the_key_file_relative_to_itself(tmp_path: Path) -> None:
    signing.write_key(tmp_path / "mavlink.key", bytes(range(32)))
    path = tmp_path / "vehicle.toml"
    path.write_text('id = "1"\nmavlink_key_file = "mavlink.key"\n')
    cfg = vconfig.load(str(path))
    assert cfg.mavlink_key == bytes(range(32)).hex()
    assert mavsigning.load(cfg.mavlink_key, 1.8e9) is not None
    assert mavsigning.load(vconfig.load(None).mavlink_key, 1.8e9) is None


@pytest.mark.parametrize("text", ["nothex", "00" * 31])
def test_a_bad_key_is_one_clear_error(tmp_path: Path, text: str) -> None:
    (tmp_path / "bad.key").write_text(text)
    path = tmp_path / "vehicle.toml"
    path.write_text('mavlink_key_file = "bad.key"\n')
    with pytest.raises(vconfig.ConfigFileError, match=r"bad\.key"):
        vconfig.load(str(path))
    done = run_uav("vehicle", "--id", "1", "--mavlink-key", str(tmp_path / "bad.key"))
    assert done.returncode == 2
    assert done.stderr.startswith("uav: error: ")
    assert "bad.key" in done.stderr
    sim = run_uav("sim", "--mavlink-key", str(tmp_path / "bad.key"))
    assert sim.returncode == 2
    assert "--mavlink-key" in sim.stderr
    assert "bad.key" in sim.stderr
