"""The lossy-link relay: its model (in order, delays, loss as stalls, cuts) and the relay
process on loopback (bytes intact through delay, jitter and loss; cuts close both ends)."""

from __future__ import annotations

import json
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import Proc, free_port

from vehicles.bench.relay import Impairment, LinkModel


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.0, 0.5), min_size=1, max_size=50), st.integers(0, 2**16))
def test_chunks_stay_in_order_and_are_never_early(gaps: list[float], seed: int) -> None:
    model = LinkModel(seed, Impairment(delay_ms=50, jitter_ms=30, loss=0.2))
    now, last = 0.0, 0.0
    for gap in gaps:
        now += gap
        at = model.deliver_at(0, now)
        assert at >= now + 0.05
        assert at >= last
        last = at
    assert last <= now + 0.05 + 0.03 + 0.2 * len(gaps)


def test_loss_stalls_a_chunk_by_the_retransmission_timeout() -> None:
    model = LinkModel(7, Impairment(loss=0.3, rto_ms=200))
    times = [model.deliver_at(0, float(i)) - float(i) for i in range(2000)]
    stalled = sum(1 for t in times if t > 0.1)
    assert stalled == model.lost
    assert 450 < model.lost < 750  # about 30 %
    assert max(times) == pytest.approx(0.2)


def test_directions_are_independent_and_cuts_follow_their_rate() -> None:
    model = LinkModel(3, Impairment(delay_ms=100, cut_per_s=2.0))
    assert model.deliver_at(0, 0.0) == pytest.approx(0.1)
    assert model.deliver_at(1, 0.0) == pytest.approx(0.1)
    cuts = sum(model.cut(0.1) for _ in range(5000))  # 500 s
    assert 850 < cuts < 1150


@pytest.mark.parametrize(
    "text", ['{"delay": 5}', '{"loss": 1.0}', '{"delay_ms": -1}', "[1]", '{"loss": "x"}']
)
def test_a_bad_control_file_is_one_clear_error(text: str) -> None:
    with pytest.raises(ValueError, match=r"control file|could not convert"):
        Impairment.parse(text)


@pytest.fixture
def echo() -> Iterator[int]:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            threading.Thread(target=_echo, args=(conn,), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    yield port
    server.close()


def _echo(conn: socket.socket) -> None:
    with conn:
        while data := conn.recv(65536):
            conn.sendall(data)


def _relay(tmp_path: Path, target: int, impairment: dict[str, float]) -> tuple[Proc, int]:
    control = tmp_path / "link.json"
    control.write_text(json.dumps(impairment))
    port = free_port()
    proc = Proc([sys.executable, "-m", "vehicles.bench.relay", "--listen", f"127.0.0.1:{port}",
                 "--target", f"127.0.0.1:{target}", "--control", str(control)])  # fmt: skip
    proc.wait_for("relay ready")
    return proc, port


def test_bytes_pass_intact_and_in_order_through_delay_jitter_and_loss(
    tmp_path: Path, echo: int
) -> None:
    proc, port = _relay(tmp_path, echo, {"delay_ms": 20, "jitter_ms": 20, "loss": 0.2})
    try:
        sent = bytes(range(256)) * 2000  # 512 kB
        with socket.create_connection(("127.0.0.1", port), timeout=30) as conn:
            threading.Thread(target=conn.sendall, args=(sent,), daemon=True).start()
            got = bytearray()
            while len(got) < len(sent):
                chunk = conn.recv(65536)
                assert chunk, "closed early"
                got += chunk
        assert bytes(got) == sent
    finally:
        proc.stop()
    assert proc.wait_for(r"relay stopped: \d+ chunks lost")


def _closed_within(conn: socket.socket, exchanges: int) -> bool:
    """Whether the relay closes ``conn`` within ``exchanges`` round trips."""
    for _ in range(exchanges):
        try:
            conn.sendall(b"x")
            if not conn.recv(16):
                return True
        except ConnectionError:
            return True
    return False


def test_a_cut_closes_the_connection_and_the_next_one_works(tmp_path: Path, echo: int) -> None:
    proc, port = _relay(tmp_path, echo, {"cut_per_s": 50.0})
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=10) as conn:
            assert _closed_within(conn, 100_000)
        (tmp_path / "link.json").write_text("{}")
        proc.wait_for("relay ready")
        deadline = time.monotonic() + 30.0  # the control file is polled: cuts may go on a while
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=10) as conn:
                    conn.sendall(b"ping")
                    if conn.recv(16) == b"ping":
                        break
            except ConnectionError:
                pass
            assert time.monotonic() < deadline, "no clean connection after the cuts stopped"
            time.sleep(0.05)
    finally:
        proc.stop()
