"""The command library's registry: named commands with argument schemas and handlers.

Add a command without touching the agent::

    from fabric.arguments import Args
    from vehicles.agent.flow import Cmd, Context, Flow
    from vehicles.agent.registry import command

    class PhotoArgs(Args, frozen=True):
        count: int = 1

    @command("photo", PhotoArgs)
    def photo(ctx: Context, args: PhotoArgs) -> Flow:
        result = yield Cmd(203, (0, 0, 0, 0, 1))  # MAV_CMD_DO_DIGICAM_CONTROL
        ...
        return {"count": args.count}

and load the module with ``uav vehicle --plugin mypackage.photo`` (or ``plugins`` in the
config file, or an entry point in the ``uav.vehicle_commands`` group). ``kind`` tells
the executor how to arbitrate it: ``plain``, ``motion`` or ``setpoint``. ``check``, a
function of the converted arguments returning "" or the sentence of a refusal, judges
what a schema cannot (a mode name the autopilot knows) before the command is queued.
"""

from __future__ import annotations

import importlib
import logging
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial
from importlib.metadata import entry_points
from typing import Any, TypeVar

import msgspec

from fabric.arguments import Args, NoArgs
from fabric.keys import validate_name
from fabric.messages import printable
from vehicles.agent.executor import Kind
from vehicles.agent.flow import Context, Flow

log = logging.getLogger(__name__)

Handler = Callable[[Context, Any], Flow]
Check = Callable[[Any], str]  # converted arguments -> "" or why they are refused
H = TypeVar("H", bound=Handler)


class PluginError(Exception):
    """A plugin module that cannot be imported; the message is one line saying why."""


class ArgumentError(ValueError):
    """Arguments that do not fit the command's schema; the message names the field."""


@dataclass(frozen=True)
class CommandSpec:
    name: str
    args_type: type[Args]
    handler: Handler
    kind: Kind = "plain"
    needs_link: bool = True  # refused while the autopilot link is down
    doc: str = ""
    check: Check | None = None  # judged on admission, before the command may take control


class Registry:
    def __init__(self) -> None:
        self._specs: dict[str, CommandSpec] = {}

    def command(
        self, name: str, args_type: type[Args] = NoArgs, *, kind: Kind = "plain",
        needs_link: bool = True, check: Check | None = None,
    ) -> Callable[[H], H]:  # fmt: skip
        """Decorator registering a handler generator under ``name`` (snake_case)."""
        validate_name(name, "command name")

        def register(handler: H) -> H:
            doc = (handler.__doc__ or "").strip().split("\n")[0]
            self._specs[name] = CommandSpec(name, args_type, handler, kind, needs_link, doc,
                                            check)  # fmt: skip
            return handler

        return register

    def get(self, name: str) -> CommandSpec | None:
        return self._specs.get(name)

    def names(self) -> list[str]:
        return sorted(self._specs)

    def validate(self, spec: CommandSpec, args: dict[str, Any]) -> Args:
        """``args`` converted to the command's schema, or :class:`ArgumentError`."""
        try:
            converted = msgspec.convert(args, spec.args_type, str_keys=True)
        except msgspec.ValidationError as exc:
            text = printable(str(exc).replace("`$", "`$.args"))
            if "- at" not in text:
                text += " - at `$.args`"
            raise ArgumentError(f"{spec.name}: {text}") from None
        if spec.check is not None and (reason := spec.check(converted)):
            raise ArgumentError(f"{spec.name}: {reason}")
        return converted


REGISTRY = Registry()
command = REGISTRY.command


def load_plugins(modules: Iterable[str] = ()) -> list[str]:
    """Import plugin modules (their decorators register commands); entry points too.

    A module that cannot be imported raises :class:`PluginError`, one line: the module
    missing (with the ``PYTHONPATH`` hint), or the error its import raised and where."""
    loaded = []
    for ep in entry_points(group="uav.vehicle_commands"):
        _guarded(ep.value, f"entry point {ep.name!r} of uav.vehicle_commands", ep.load)
        loaded.append(ep.value)
    for module in modules:
        _guarded(module, "--plugin", partial(importlib.import_module, module))
        loaded.append(module)
    return loaded


def _guarded(module: str, what: str, load: Callable[[], object]) -> None:
    try:
        load()
    except ModuleNotFoundError as exc:
        name = module.partition(":")[0]
        missing = exc.name or name
        if name != missing and not name.startswith(missing + "."):
            raise PluginError(
                f"plugin {module} ({what}) imports {missing!r}, which is not installed "
                "(pip install it into this environment)"
            ) from None
        raise PluginError(
            f"cannot import plugin {module} ({what}): no module named {missing!r}; is the "
            "directory holding it on PYTHONPATH? (e.g. PYTHONPATH=/path/to/plugins uav "
            "vehicle ...)"
        ) from None
    except SyntaxError as exc:
        raise PluginError(f"cannot import plugin {module} ({what}): syntax error in "
                          f"{exc.filename}, line {exc.lineno}: {exc.msg}") from None  # fmt: skip
    except Exception as exc:  # the user's module: whatever its import raised, one line
        last = traceback.extract_tb(exc.__traceback__)[-1]
        log.debug("plugin %s", module, exc_info=True)
        raise PluginError(
            f"cannot import plugin {module} ({what}): {type(exc).__name__}: "
            f"{printable(str(exc))} (at {last.filename}, line {last.lineno}; uav -vv for "
            "the traceback)"
        ) from None
