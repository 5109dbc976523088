"""Which programs of a run config are mission agents, and the restart policy they get."""

from __future__ import annotations

from pathlib import Path

import pytest

from fabric import node_config
from fabric.errors import ConfigError
from fabric.node_config import AgentSection, NodeConfig


@pytest.mark.parametrize(
    ("command", "mission"),
    [
        (["uav", "agent", "croprow", "--vehicle", "1"], True),
        (["uav", "agent", "circle", "--vehicle", "1", "--start", "now"], True),
        (["/opt/uav-fabric/.venv/bin/uav", "agent", "croprow"], True),
        (["python3", "-m", "fabric.cli", "agent", "circle"], True),
        (["uav", "agent", "ndvi", "--vehicle", "1"], False),
        (["uav", "ls", "--watch"], False),
        (["echo", "agent", "croprow"], False),  # not uav
        (["sh", "-c", "uav agent croprow --vehicle 1"], False),  # a wrapper: mission = true
    ],
)
def test_mission_agents_are_recognised_by_their_command_line(
    command: list[str], mission: bool
) -> None:
    assert node_config.is_mission(AgentSection(name="a", command=command)) is mission
    assert node_config.is_mission(AgentSection(name="a", command=command, mission=True))


def test_a_mission_agent_defaults_to_on_failure_and_others_to_always() -> None:
    config = NodeConfig(agents=[
        AgentSection(name="croprow", command=["uav", "agent", "croprow", "--vehicle", "1"]),
        AgentSection(name="ndvi", command=["uav", "agent", "ndvi", "--vehicle", "1"]),
        AgentSection(name="mine", command=["./fly.sh"], mission=True, restart="never"),
    ])  # fmt: skip
    progs = {p.name: p for p in node_config.programs(config, Path("."))}
    assert (progs["croprow"].restart, progs["croprow"].mission) == ("on-failure", True)
    assert (progs["ndvi"].restart, progs["ndvi"].mission) == ("always", False)
    assert (progs["mine"].restart, progs["mine"].mission) == ("never", True)


def test_restart_always_is_refused_for_a_mission_agent(tmp_path: Path) -> None:
    path = tmp_path / "pi.toml"
    path.write_text("[[agents]]\nname = 'mine'\ncommand = ['./fly.sh']\nmission = true\n"
                    "restart = 'always'\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"mine: restart = \"always\" is refused"):
        node_config.load(str(path))
