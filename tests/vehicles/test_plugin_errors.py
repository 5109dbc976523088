"""A `--plugin` module that cannot be imported is one line, with the PYTHONPATH hint when the
module itself is missing, before the agent opens a session."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from support import ROOT, UAV, free_port

from vehicles.agent.registry import PluginError, load_plugins

PLUGINS = {
    "crashing": 'raise RuntimeError("no camera on this bench")\n',
    "broken": "def photo(:\n",
    "needy": "import a_module_nobody_installed\n",
}


@pytest.fixture
def plugin_dir(tmp_path: Path) -> Path:
    for name, body in PLUGINS.items():
        (tmp_path / f"{name}.py").write_text(body)
    return tmp_path


@pytest.mark.parametrize(
    ("module", "says"),
    [
        ("mypackage.photo", "no module named 'mypackage'; is the directory holding it on "
         "PYTHONPATH? (e.g. PYTHONPATH=/path/to/plugins uav vehicle ...)"),
        ("crashing", "RuntimeError: no camera on this bench (at "),
        ("broken", "syntax error in "),
        ("needy", "imports 'a_module_nobody_installed', which is not installed"),
    ],
)  # fmt: skip
def test_a_plugin_that_cannot_load_is_one_line(plugin_dir: Path, module: str, says: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(plugin_dir)}
    autopilot = f"tcp:127.0.0.1:{free_port()}"
    done = subprocess.run(
        [*UAV, "vehicle", "--id", "1", "--autopilot", autopilot, "--plugin", module,
         "--no-multicast"],
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=env, check=False,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("uav: error: "), done.stderr
    assert module in done.stderr
    assert says in done.stderr
    assert "Traceback" not in done.stderr
    assert "online" not in done.stdout  # refused before the session opened


def test_the_loader_raises_its_own_error(plugin_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(plugin_dir))
    with pytest.raises(PluginError, match=r"^cannot import plugin broken \(--plugin\): syntax"):
        load_plugins(["broken"])
