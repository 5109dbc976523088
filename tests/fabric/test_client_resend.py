"""The client re-sends an unanswered command (real zenoh sessions on a loopback router)."""

from __future__ import annotations

import pytest
from responder import make_responder

from fabric import discovery
from fabric.client import AckTimeoutError, Client
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration


def client_profile(ep: str) -> Profile:
    return Profile(mode="client", connect=(ep,), multicast=False)


def test_a_command_sent_before_its_vehicle_is_there_is_sent_again_when_it_comes(
    router: str,
) -> None:
    with open_session(client_profile(router)) as zs, open_session(client_profile(router)) as zv:
        client = Client(zs, "op")
        handle = client.send("9", "get_position")  # nobody answers for 9 yet
        with pytest.raises(AckTimeoutError):
            handle.wait(0.2)
        endpoint = make_responder(zv, "9")
        token = discovery.declare_vehicle(zv, "9")  # its liveliness: the client re-sends now
        ack = handle.wait(20)
        assert ack.status == "done"
        assert handle.sends >= 2
        assert not handle.unanswered
        token.undeclare()
        endpoint.close()
        client.close()


def test_an_unanswered_command_is_sent_again_on_its_timer_alone(router: str) -> None:
    """No liveliness news at all: the re-send timer brings the answer, also for a
    command sent when every earlier one had been answered (the thread idle)."""
    with open_session(client_profile(router)) as zs, open_session(client_profile(router)) as zv:
        client = Client(zs, "op")
        endpoint = make_responder(zv, "6")
        assert client.send("6", "get_position").wait(20).status == "done"
        endpoint.close()
        handle = client.send("6", "get_position")
        with pytest.raises(AckTimeoutError):
            handle.wait(0.3)
        endpoint = make_responder(zv, "6")  # no token: only the timer can tell
        assert handle.wait(20).status == "done"
        assert handle.sends >= 2
        endpoint.close()
        client.close()


def test_an_unanswered_command_expires_in_the_client_when_its_ttl_ends(router: str) -> None:
    with open_session(client_profile(router)) as zs:
        client = Client(zs, "op")
        handle = client.send("8", "get_position", ttl_s=1.5)
        ack = handle.wait(20)  # the client's own report, not a vehicle's
        assert ack.status == "expired"
        assert handle.unanswered
        assert ack.detail.startswith("no answer from vehicle 8 within its ttl of 1.5 s (sent ")
        client.close()


def test_without_a_resend_policy_nothing_is_sent_again(router: str) -> None:
    with open_session(client_profile(router)) as zs, open_session(client_profile(router)) as zv:
        client = Client(zs, "op", resend=None)
        handle = client.send("7", "get_position", ttl_s=1.0)
        endpoint = make_responder(zv, "7")
        token = discovery.declare_vehicle(zv, "7")
        with pytest.raises(AckTimeoutError):
            handle.wait(3.0)
        assert handle.sends == 1
        token.undeclare()
        endpoint.close()
        client.close()
