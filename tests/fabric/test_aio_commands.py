"""The asyncio client's typed commands: generated from the registry and up to date, checked
against the schemas before sending; the mailbox behind its telemetry streams."""

from __future__ import annotations

import asyncio
import inspect
import threading

import pytest

from fabric import aio_commands
from fabric.aio import ArgumentsError, Fleet, Vehicle, validate
from fabric.arguments import Waypoint
from fabric.mailbox import Mailbox, MailboxClosedError
from vehicles.agent import apigen
from vehicles.agent.commands import library
from vehicles.agent.registry import REGISTRY


def test_the_generated_module_is_up_to_date() -> None:
    assert apigen.TARGET.read_text() == apigen.formatted(apigen.source()), (
        "fabric/aio_commands.py is stale: run python -m vehicles.agent.apigen"
    )


def test_every_built_in_command_has_its_schema_and_a_method() -> None:
    assert library.MODULES
    names = sorted(spec.name for spec in apigen.built_in())
    assert sorted(aio_commands.SCHEMAS) == names
    for name in names:
        spec = REGISTRY.get(name)
        assert spec is not None
        assert aio_commands.SCHEMAS[name] is spec.args_type
        for kind in (Vehicle, Fleet):
            assert inspect.iscoroutinefunction(getattr(kind, name)), (kind, name)


def test_a_method_takes_the_schema_fields_as_keywords() -> None:
    sig = inspect.signature(Vehicle.takeoff)
    assert sig.parameters["alt_m"].default == 10.0
    assert sig.parameters["alt_m"].kind is inspect.Parameter.KEYWORD_ONLY
    goto = inspect.signature(Vehicle.goto)
    assert goto.parameters["lat_deg"].default is inspect.Parameter.empty  # required
    assert "``alt_m``: >= 0.5, <= 1000." in (Vehicle.goto.__doc__ or "")


def test_arguments_are_checked_before_sending() -> None:
    assert validate("takeoff", {"alt_m": 10}) == {"alt_m": 10}
    assert validate("takeOff", {"alt_m": 10}) == {"alt_m": 10}  # the thesis' name
    assert validate("spray", {"on": True, "rate": None}) == {"on": True}  # unset: not sent
    waypoint = Waypoint(lat_deg=-35.36, lon_deg=149.16, alt_m=10)
    assert validate("mission", {"waypoints": [waypoint]})["waypoints"][0]["alt_m"] == 10
    with pytest.raises(ArgumentsError, match=r"takeoff: .*`\$\.args\.alt_m`"):
        validate("takeoff", {"alt_m": 5000})
    with pytest.raises(ArgumentsError, match=r"unknown field `altitude` - at `\$\.args`"):
        validate("takeoff", {"altitude": 5})
    assert validate("photo", {"count": 3}) == {"count": 3}  # a plugin's: the vehicle judges


def test_a_mailbox_keeps_the_newest_and_wakes_its_reader_once_per_turn() -> None:
    async def scenario() -> tuple[list[int], int, int]:
        loop = asyncio.get_running_loop()
        box: Mailbox[int] = Mailbox(loop, size=3)
        scheduled = 0
        original = loop.call_soon_threadsafe

        def counting(*args: object) -> object:
            nonlocal scheduled
            scheduled += 1
            return original(*args)  # type: ignore[arg-type]

        loop.call_soon_threadsafe = counting  # type: ignore[method-assign]
        writer = threading.Thread(target=lambda: [box.put(i) for i in range(1000)])
        writer.start()
        writer.join()
        got = [await box.get() for _ in range(3)]
        box.close()
        with pytest.raises(MailboxClosedError):
            await box.get()
        return got, box.dropped, scheduled

    got, dropped, scheduled = asyncio.run(scenario())
    assert got == [997, 998, 999]
    assert dropped == 997
    assert scheduled <= 2  # one wake-up for the burst (and one for close)


def test_a_put_after_the_loop_closed_is_harmless() -> None:
    loop = asyncio.new_event_loop()
    box: Mailbox[int] = Mailbox(loop)
    loop.close()
    box.put(1)  # a zenoh thread after the user's loop ended: no exception escapes
    assert box.dropped == 0
