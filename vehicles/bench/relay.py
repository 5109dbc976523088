"""A slow, lossy link as a userspace TCP relay (this kernel has no netem qdisc).

``python -m vehicles.bench.relay --listen HOST:PORT --target HOST:PORT --control FILE``
accepts TCP connections and relays each to the target, both ways, through a
:class:`LinkModel` whose settings come from the JSON control file (re-read whenever it
changes; absent or ``{}``: a clean link):

- ``delay_ms`` and ``jitter_ms``: every chunk is held ``delay_ms`` plus up to
  ``jitter_ms`` (uniform) before it goes on; chunks stay in order, as TCP keeps them;
- ``loss``: the chance a chunk is lost on the air. TCP sends a lost segment again after a
  retransmission timeout, so a lost chunk stalls its direction by ``rto_ms`` (200 ms,
  Linux's least) and the chunks behind it with it: loss over TCP is latency, not holes;
- ``cut_per_s``: the rate of cuts: every connection through the relay is closed at once
  (as a radio dropping the association), and the ends must connect again.

The model is sans-IO and seeded (``--seed``), so a run's schedule can be replayed. The
shell is one asyncio loop; it prints ``relay ready`` once it listens.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import random
import signal
import sys
from dataclasses import dataclass, fields
from pathlib import Path

CHUNK = 65536
QUEUE_CHUNKS = 256  # in flight per direction, at most (then reading waits: backpressure)
POLL_S = 0.1  # the control file's poll and the cuts' dice


@dataclass(frozen=True)
class Impairment:
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    rto_ms: float = 200.0
    cut_per_s: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Impairment:
        """From the control file's JSON; unknown or bad values are a ``ValueError``."""
        raw = json.loads(text or "{}")
        known = {f.name for f in fields(cls)}
        if not isinstance(raw, dict) or set(raw) - known:
            raise ValueError(f"control file: expected an object of {sorted(known)}: {raw!r}")
        made = cls(**{k: float(v) for k, v in raw.items()})
        if min(made.delay_ms, made.jitter_ms, made.rto_ms, made.cut_per_s) < 0 or not (
            0.0 <= made.loss < 1.0
        ):
            raise ValueError(f"control file: negative times or loss outside [0, 1): {raw!r}")
        return made


class LinkModel:
    """When each chunk of one direction is delivered, and when the link is cut."""

    def __init__(self, seed: int = 0, impairment: Impairment | None = None) -> None:
        self.rng = random.Random(seed)
        self.impairment = impairment or Impairment()
        self._last: dict[int, float] = {}  # per direction: when its last chunk goes out
        self.lost = 0
        self.cuts = 0

    def deliver_at(self, direction: int, now: float) -> float:
        """The time a chunk read at ``now`` on ``direction`` is written on (in order)."""
        imp = self.impairment
        at = now + (imp.delay_ms + self.rng.uniform(0.0, imp.jitter_ms)) / 1000.0
        if imp.loss and self.rng.random() < imp.loss:
            self.lost += 1
            at += imp.rto_ms / 1000.0
        at = max(at, self._last.get(direction, at))
        self._last[direction] = at
        return at

    def forget(self, direction: int) -> None:
        self._last.pop(direction, None)

    def cut(self, dt_s: float) -> bool:
        """Whether the link is cut within the next ``dt_s`` seconds."""
        rate = self.impairment.cut_per_s
        if rate > 0 and self.rng.random() < rate * dt_s:
            self.cuts += 1
            return True
        return False


class Relay:
    def __init__(self, target: tuple[str, int], control: Path | None, seed: int) -> None:
        self.target = target
        self.control = control
        self.model = LinkModel(seed)
        self._text: str | None = None  # the control file as last read
        self._writers: set[asyncio.StreamWriter] = set()
        self._directions = 0

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.target)
        except OSError:
            writer.close()
            return
        self._writers |= {writer, up_writer}
        base = self._directions
        self._directions += 2
        await asyncio.gather(
            self._pump(reader, up_writer, base), self._pump(up_reader, writer, base + 1),
            return_exceptions=True,
        )  # fmt: skip
        for w in (writer, up_writer):
            self._writers.discard(w)
            w.close()

    async def _pump(self, src: asyncio.StreamReader, dst: asyncio.StreamWriter, d: int) -> None:
        """One direction: read on at once, write each chunk when the model says (the link
        pipelines: a chunk's delay does not hold back the reading of the next)."""
        loop = asyncio.get_running_loop()
        chunks: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue(QUEUE_CHUNKS)
        writer = asyncio.create_task(self._deliver(chunks, dst))
        try:
            while data := await src.read(CHUNK):
                await chunks.put((self.model.deliver_at(d, loop.time()), data))
        except (ConnectionError, OSError):
            pass
        finally:
            await chunks.put((0.0, b""))  # the end, after what is in flight
            with contextlib.suppress(ConnectionError, OSError):
                await writer
            self.model.forget(d)
            dst.close()

    async def _deliver(self, chunks: asyncio.Queue[tuple[float, bytes]],
                       dst: asyncio.StreamWriter) -> None:  # fmt: skip
        loop = asyncio.get_running_loop()
        while True:
            at, data = await chunks.get()
            if not data:
                return
            if (delay := at - loop.time()) > 0:
                await asyncio.sleep(delay)
            dst.write(data)
            await dst.drain()

    def poll(self) -> None:
        """Re-read the control file if it changed (by its text: two writes within the
        file system's clock tick leave the same mtime); roll the dice for a cut."""
        if self.control is not None:
            with contextlib.suppress(FileNotFoundError):
                text = self.control.read_text()
                if text != self._text:
                    self._text = text
                    try:
                        self.model.impairment = Impairment.parse(text)
                    except ValueError as exc:
                        print(f"relay: {exc}", file=sys.stderr, flush=True)
        if self._writers and self.model.cut(POLL_S):
            for writer in list(self._writers):
                writer.transport.abort()


def _hostport(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    try:
        return host, int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, not {text!r}") from None


async def _serve(args: argparse.Namespace) -> None:
    relay = Relay(args.target, args.control, args.seed)
    server = await asyncio.start_server(relay.handle, *args.listen)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    print(f"relay ready {args.listen[0]}:{args.listen[1]} -> {args.target[0]}:{args.target[1]}",
          flush=True)  # fmt: skip
    async with server:
        while not stop.is_set():
            relay.poll()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), POLL_S)
    print(f"relay stopped: {relay.model.lost} chunks lost (stalled), {relay.model.cuts} cuts",
          flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicles.bench.relay", description=__doc__)
    parser.add_argument("--listen", type=_hostport, required=True, metavar="HOST:PORT")
    parser.add_argument("--target", type=_hostport, required=True, metavar="HOST:PORT")
    parser.add_argument("--control", type=Path, help="JSON impairment file (re-read on change)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        asyncio.run(_serve(args))
    except OSError as exc:
        print(f"relay: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
