"""The vehicles of one agent process: their ids, autopilot endpoints and settings.

``uav vehicle --ids 1-50 --autopilot tcp:127.0.0.1:5760+10``, or a config file that
lists vehicles (``ids = "1-50"`` or one ``[[vehicle]]`` table per vehicle):

- ids: ``1-50`` (a range of numbers; ``01-12`` keeps the width), ``1,3,7-9``,
  ``alpha,bravo``; in a file, the same string or a list (``ids = [1, 2, 3]``).
- ``KIND:HOST:PORT+STEP`` (``tcp``, ``udp``, ``udpout``; ``--autopilot`` and ``gcs``
  endpoints): each vehicle's port is ``PORT + offset * STEP``, where the offset is the id
  minus the smallest id when every id is a number (``--ids 1,3`` reaches SITL instances
  0 and 2, as ``sim_vehicle.py -I`` numbers them), else the id's place in the list.
  Two vehicles on one autopilot endpoint are refused.
- Layers, the later winning: the file's own settings (shared by every vehicle), the
  vehicle's ``[[vehicle]]`` table (tables merged key by key, so ``[vehicle.safety]``
  changes only what it names), the command line's flags. ``log_path`` may hold
  ``{id}``; shared by several vehicles, it must.
- ``fleet`` and ``plugins`` are the process's (one zenoh session, one command registry):
  a ``[[vehicle]]`` table may not set them. Without ``--ids`` the file's ``ids`` run, else
  its tables' ids; a table for an id not run is skipped, so one file serves several
  processes each given its ``--ids``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

from fabric import keys
from fabric.errors import InvalidKeyError
from vehicles.agent import config as vconfig
from vehicles.agent.config import ConfigFileError, VehicleConfig

log = logging.getLogger(__name__)

MAX_VEHICLES = 1024
DEFAULT_AUTOPILOT = "tcp:127.0.0.1:5760+10"  # SITL's instances, 10 ports apart
SHARED_ONLY = ("fleet", "plugins")
LISTING = ("ids", "vehicle")  # what makes a config file one for many vehicles


def lists_vehicles(raw: Mapping[str, object]) -> bool:
    """Whether parsed settings are those of a process for many vehicles."""
    return any(key in raw for key in LISTING)


def parse_ids(value: object, where: str = "--ids") -> list[str]:
    """Vehicle ids from ``1-50``, ``1,3,7-9``, ``alpha,bravo`` or a list of them."""
    if isinstance(value, str):
        parts = [p.strip() for p in value.split(",")]
    elif isinstance(value, list) and all(isinstance(v, (str, int)) for v in value):
        parts = [str(v) for v in value]
    else:
        raise ConfigFileError(f'{where}: expected ids such as "1-50" or [1, 2], not {value!r}')
    ids: list[str] = []
    for part in parts:
        ids += _span(part, where)
        if len(ids) > MAX_VEHICLES:
            raise ConfigFileError(f"{where}: more than {MAX_VEHICLES} vehicles")
    for vid in ids:
        try:
            keys.validate_id(vid)
        except InvalidKeyError as exc:
            raise ConfigFileError(f"{where}: {exc}") from None
    if repeated := sorted({v for v in ids if ids.count(v) > 1}):
        raise ConfigFileError(f"{where}: vehicle {', '.join(repeated)} given twice")
    return ids


def _span(part: str, where: str) -> list[str]:
    low, dash, high = part.partition("-")
    if not (dash and low.isdigit() and high.isdigit()):
        return [part]  # one id (``uav-2`` too: a range is of two numbers)
    first, last = int(low), int(high)
    if first > last:
        raise ConfigFileError(f"{where}: the range {part} runs backwards")
    if last - first >= MAX_VEHICLES:
        raise ConfigFileError(f"{where}: more than {MAX_VEHICLES} vehicles in {part}")
    width = len(low) if low.startswith("0") else 0
    return [str(i).zfill(width) for i in range(first, last + 1)]


def offsets(ids: Sequence[str]) -> list[int]:
    """Each vehicle's offset in an endpoint's step (see the module's docstring)."""
    if all(v.isdigit() for v in ids):
        first = min(int(v) for v in ids)
        return [int(v) - first for v in ids]
    return list(range(len(ids)))


def expand(text: str, offset: int, what: str) -> str:
    """``KIND:HOST:PORT+STEP`` for the vehicle at ``offset``; an endpoint without a step
    as it is."""
    head, plus, step = text.rpartition("+")
    if not plus:
        return text
    kind, _, rest = head.partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "serial":
        raise ConfigFileError(
            f"{what} {text!r}: a serial port takes no step; give each vehicle its own in a "
            "[[vehicle]] table"
        )
    if not (step.isdigit() and port.isdigit() and host):
        raise ConfigFileError(f"{what} {text!r}: expected KIND:HOST:PORT+STEP, e.g. "
                              f"{DEFAULT_AUTOPILOT}")  # fmt: skip
    number = int(port) + int(step) * offset
    if number > 65535:
        raise ConfigFileError(f"{what} {text!r}: port {number} for offset {offset} is past 65535")
    return f"{kind}:{host}:{number}"


def merged(base: Mapping[str, object], over: Mapping[str, object]) -> dict[str, object]:
    """``base`` with ``over`` on top, tables merged key by key."""
    out = dict(base)
    for key, value in over.items():
        below = out.get(key)
        if isinstance(value, Mapping) and isinstance(below, Mapping):
            out[key] = merged(below, value)
        else:
            out[key] = value
    return out


def load(
    path: str | None,
    ids: str | None,
    overrides: Mapping[str, object],
    gcs: Sequence[str] = (),
) -> list[VehicleConfig]:
    """Every vehicle's config: ``path``'s settings, its ``[[vehicle]]`` tables, then the
    flags (``overrides``: config fields, None where not given; ``gcs``: endpoints added
    to each vehicle's, steps expanded)."""
    raw = vconfig.settings(path) if path else {}
    where = path or "flags"
    tables = _tables(raw.pop("vehicle", []), where)
    listed = raw.pop("ids", None)
    if "id" in raw:
        raise ConfigFileError(f"{where}: a config for many vehicles has no `id`; give `ids` "
                              "or an `id` in each [[vehicle]] table")  # fmt: skip
    if ids is not None:
        run = parse_ids(ids)
    elif listed is not None:
        run = parse_ids(listed, f"{where}: ids")
    else:
        run = parse_ids(list(tables), f"{where}: [[vehicle]] ids")
    if not run:
        raise ConfigFileError(f"{where}: no vehicle to run")
    if skipped := [vid for vid in tables if vid not in run]:
        log.info("%s: [[vehicle]] %s not run here", where, ", ".join(skipped))
    given = {k: v for k, v in overrides.items() if v is not None}
    base = Path(path).parent if path else Path.cwd()
    configs = []
    for vid, offset in zip(run, offsets(run), strict=True):
        settings = merged(merged(raw, tables.get(vid, {})), given)
        settings["id"] = vid
        _expand_endpoints(settings, offset, [*gcs], where)
        _log_path(settings, vid)
        configs.append(vconfig.build(settings, base, f"{where} (vehicle {vid})"))
    _distinct(configs)
    return configs


def _tables(value: object, where: str) -> dict[str, dict[str, object]]:
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise ConfigFileError(f"{where}: `vehicle` must be [[vehicle]] tables")
    tables: dict[str, dict[str, object]] = {}
    for table in value:
        vid = table.get("id")
        if not isinstance(vid, (str, int)) or isinstance(vid, bool):
            raise ConfigFileError(f"{where}: a [[vehicle]] table without an `id`")
        vid = str(vid)
        if vid in tables:
            raise ConfigFileError(f"{where}: two [[vehicle]] tables for vehicle {vid}")
        if shared := [k for k in SHARED_ONLY if k in table]:
            raise ConfigFileError(f"{where}: vehicle {vid}: {', '.join(shared)} is the "
                                  "process's, set it outside the [[vehicle]] tables")  # fmt: skip
        tables[vid] = {k: v for k, v in table.items() if k != "id"}
    return tables


def _expand_endpoints(
    settings: dict[str, object], offset: int, gcs_flags: list[str], where: str
) -> None:
    autopilot = settings.get("autopilot", DEFAULT_AUTOPILOT)
    if not isinstance(autopilot, str):
        raise ConfigFileError(f"{where}: autopilot must be a string, not {autopilot!r}")
    settings["autopilot"] = expand(autopilot, offset, "autopilot")
    own = settings.get("gcs", [])
    if not isinstance(own, list) or not all(isinstance(g, str) for g in own):
        raise ConfigFileError(f"{where}: gcs must be a list of endpoints, not {own!r}")
    settings["gcs"] = [expand(g, offset, "gcs") for g in [*own, *gcs_flags]]


def _log_path(settings: dict[str, object], vid: str) -> None:
    path = settings.get("log_path")
    if isinstance(path, str) and "{id}" in path:
        settings["log_path"] = path.replace("{id}", vid)


def _distinct(configs: list[VehicleConfig]) -> None:
    """No two vehicles on one autopilot, nor writing one flight log."""
    autopilots: dict[str, str] = {}
    logs: dict[str, str] = {}
    for cfg in configs:
        other = autopilots.setdefault(cfg.autopilot, cfg.id)
        if other != cfg.id:
            raise ConfigFileError(
                f"vehicles {other} and {cfg.id} are both on autopilot {cfg.autopilot}: give "
                f"the port a step (e.g. {DEFAULT_AUTOPILOT}) or each vehicle its own"
            )
        other = logs.setdefault(cfg.log_path, cfg.id) if cfg.log_path else cfg.id
        if other != cfg.id:
            raise ConfigFileError(f"vehicles {other} and {cfg.id} would share the flight log "
                                  f"{cfg.log_path}: put {{id}} in log_path")  # fmt: skip
