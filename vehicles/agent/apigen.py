"""Writes ``fabric/aio_commands.py``: a typed asyncio method per command of the registry.

Each built-in command's argument schema (its msgspec Struct in ``fabric/arguments.py``)
becomes the keyword-only parameters of one method, with the schema's defaults and its
bounds in the docstring, so that ``await v.takeoff(alt_m=10)`` is checked by mypy and an
IDE completes it. Run ``python -m vehicles.agent.apigen`` after changing a command's
schema; ``tests/fabric/test_aio_commands.py`` fails while the file is stale.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import types
import typing
from pathlib import Path
from typing import Any

import msgspec

from fabric import arguments
from vehicles.agent.commands import library
from vehicles.agent.registry import REGISTRY, CommandSpec

TARGET = Path(__file__).resolve().parents[2] / "fabric" / "aio_commands.py"
_BOUNDS = (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"), ("min_length", "length >="),
           ("max_length", "length <="), ("pattern", "matching"))  # fmt: skip

HEADER = '''"""Typed asyncio methods, one per built-in vehicle command (generated: do not edit).

Written by ``python -m vehicles.agent.apigen`` from the command registry's argument
schemas (``fabric/arguments.py``); :mod:`fabric.aio` gives them to a vehicle (``R``: the
command's result) and to the fleet (``R``: the result of each vehicle).
"""

from __future__ import annotations

from typing import Any, Generic, Literal, TypeVar

from fabric import arguments as a

R = TypeVar("R")

SCHEMAS: dict[str, type[a.Args]] = {
'''


def render(tp: Any) -> str:
    """A type as source text, bounds (``Annotated``) left to the docstring."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return render(typing.get_args(tp)[0])
    if tp is type(None):
        return "None"
    if origin in (typing.Union, types.UnionType):
        return " | ".join(render(t) for t in typing.get_args(tp))
    if origin is typing.Literal:
        return f"Literal[{', '.join(repr(v) for v in typing.get_args(tp))}]"
    if origin is list or origin is dict:
        kind = "list" if origin is list else "dict"
        return f"{kind}[{', '.join(render(t) for t in typing.get_args(tp))}]"
    if tp is Any:
        return "Any"
    name = str(getattr(tp, "__name__", ""))
    assert isinstance(tp, type), tp
    return f"a.{name}" if getattr(arguments, name, None) is tp else name


def _bound(value: Any) -> str:
    """A bound as written the same whatever its type: ``Annotated`` types are cached by
    equality, so ``Meta(le=1)`` may come back as another module's ``Meta(le=1.0)``."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def limits(tp: Any) -> str:
    """``>= 0.5, <= 1000`` from the schema's ``Meta``, or ""."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        metas = [m for m in typing.get_args(tp)[1:] if isinstance(m, msgspec.Meta)]
        return ", ".join(f"{word} {_bound(getattr(m, attr))}" for m in metas
                         for attr, word in _BOUNDS if getattr(m, attr) is not None)  # fmt: skip
    if origin in (typing.Union, types.UnionType):
        return ", ".join(found for t in typing.get_args(tp) if (found := limits(t)))
    return ""


def method(spec: CommandSpec) -> str:
    """One ``async def`` of :class:`Commands` for ``spec``."""
    params, passed, notes = ["self", "*"], [], []
    for f in msgspec.structs.fields(spec.args_type):
        default = "" if f.required else f" = {f.default!r}"
        params.append(f"{f.name}: {render(f.type)}{default}")
        passed.append(f'"{f.name}": {f.name}')
        if found := limits(f.type):
            notes.append(f"``{f.name}``: {found}.")
    params.append("ack_timeout_s: float | None = None")
    text = '"""' + (spec.doc or f"The ``{spec.name}`` command.")
    doc = textwrap.wrap(text, 92, initial_indent=" " * 8, subsequent_indent=" " * 8)
    if notes:
        doc += ["", *(f"        {n}" for n in notes), '        """']
    else:
        doc[-1] += '"""'
    call = f'        return await self._run("{spec.name}", {{{", ".join(passed)}}}, ack_timeout_s)'
    head = [f"    async def {spec.name}(", *(f"        {p}," for p in params), "    ) -> R:"]
    return "\n".join([*head, *doc, call])


def built_in() -> list[CommandSpec]:
    """The built-in commands (a plugin loaded into this process registers beside them)."""
    assert library.MODULES  # every built-in command is registered
    specs = [spec for name in REGISTRY.names() if (spec := REGISTRY.get(name)) is not None]
    return [s for s in specs if s.handler.__module__.startswith("vehicles.agent.commands.")]


def source() -> str:
    specs = built_in()
    table = "".join(f'    "{s.name}": a.{s.args_type.__name__},\n' for s in specs)
    methods = "\n\n".join(method(s) for s in specs)
    return (
        HEADER + table + "}\n\n\n"
        "class Commands(Generic[R]):\n"
        '    """The built-in commands; ``_run(name, args, ack_timeout_s)`` sends one."""\n\n'
        "    async def _run(\n"
        "        self, name: str, args: dict[str, Any], ack_timeout_s: float | None\n"
        "    ) -> R:\n"
        "        raise NotImplementedError\n\n" + methods + "\n"
    )


def formatted(text: str) -> str:
    """``text`` as ``ruff format`` writes it (the project's style: the file is linted)."""
    done = subprocess.run([sys.executable, "-m", "ruff", "format", "--stdin-filename",
                           str(TARGET), "-"], input=text, capture_output=True, text=True,
                          check=True)  # fmt: skip
    return done.stdout


def main() -> int:
    text = formatted(source())
    if TARGET.exists() and TARGET.read_text() == text:
        return 0
    TARGET.write_text(text)
    print(f"wrote {TARGET}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
