"""Transports: non-blocking writes keep what the link did not take, in order."""

from __future__ import annotations

import select
import socket
from collections.abc import Iterator

import pytest

from vehicles.agent import link
from vehicles.agent.link import LinkClosedError, LinkError, TcpTransport, parse_endpoint


@pytest.fixture
def pair() -> Iterator[tuple[TcpTransport, socket.socket]]:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    transport = TcpTransport(parse_endpoint(f"tcp:127.0.0.1:{port}"))
    peer, _ = server.accept()
    server.close()
    yield transport, peer
    transport.close()
    peer.close()


def _read_all(peer: socket.socket, want: int, transport: TcpTransport) -> bytes:
    got = bytearray()
    while len(got) < want:
        transport.flush()
        readable, _, _ = select.select([peer], [], [], 5.0)
        assert readable, f"stalled at {len(got)} of {want} bytes"
        got += peer.recv(1 << 20)
    return bytes(got)


def test_small_writes_go_out_at_once(pair: tuple[TcpTransport, socket.socket]) -> None:
    transport, peer = pair
    transport.write(b"frame-1")
    transport.write(b"frame-2")
    assert transport.pending == 0
    assert _read_all(peer, 14, transport) == b"frame-1frame-2"


def test_what_the_link_did_not_take_waits_in_order(
    pair: tuple[TcpTransport, socket.socket], monkeypatch: pytest.MonkeyPatch
) -> None:
    transport, peer = pair
    monkeypatch.setattr(link, "MAX_PENDING_BYTES", 64 << 20)
    chunks = [bytes([i]) * 65536 for i in range(64)]  # 4 MiB: more than the socket buffers
    for chunk in chunks:
        transport.write(chunk)
    assert transport.pending > 0  # the writes returned anyway: nothing blocked
    assert _read_all(peer, 64 * 65536, transport) == b"".join(chunks)
    assert transport.pending == 0


def _flood(transport: TcpTransport, count: int, size: int) -> None:
    for _ in range(count):
        transport.write(b"x" * size)
        select.select([], [], [], 0.001)


def test_a_link_that_far_behind_is_closed(pair: tuple[TcpTransport, socket.socket]) -> None:
    transport, _peer = pair
    with pytest.raises(LinkClosedError, match="did not take"):
        _flood(transport, 1000, 65536)  # nobody reads: the kernel's buffers, then ours, fill


def test_a_write_to_a_closed_peer_is_link_closed(
    pair: tuple[TcpTransport, socket.socket],
) -> None:
    transport, peer = pair
    peer.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    peer.close()  # a reset, as when the autopilot process dies
    with pytest.raises(LinkClosedError):
        _flood(transport, 100, 1024)


def test_the_zenoh_spelling_of_an_autopilot_gets_the_mavlink_one() -> None:
    with pytest.raises(LinkError, match=r"did you mean tcp:127\.0\.0\.1:5760\?"):
        parse_endpoint("tcp/127.0.0.1:5760")
