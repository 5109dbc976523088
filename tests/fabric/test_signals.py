"""Ctrl-C reaches a program whichever of its threads the kernel hands the signal to
(``fabric.signals``): the waits wake, in process and in real ``uav`` processes whose
signal lands on one of zenoh's threads."""

from __future__ import annotations

import ctypes
import os
import platform
import queue
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import UAV, Proc, endpoint, free_port

from fabric import signals

# tgkill(2): a signal to one thread of a process (Python has no call for another process's)
_TGKILL = {"x86_64": 234, "aarch64": 131}.get(platform.machine())


def _kill_other_thread_soon(sig: int, delay_s: float = 0.3) -> threading.Thread:
    """A thread that, after ``delay_s``, sends ``sig`` to itself: the C handler runs there,
    not on the main thread."""

    def fire() -> None:
        time.sleep(delay_s)
        signal.pthread_kill(threading.get_ident(), sig)

    thread = threading.Thread(target=fire, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def usr1_sets() -> Iterator[threading.Event]:
    stop = threading.Event()
    before = signal.signal(signal.SIGUSR1, lambda *_: stop.set())
    yield stop
    signal.signal(signal.SIGUSR1, before)


def test_wait_wakes_when_another_thread_takes_the_signal(usr1_sets: threading.Event) -> None:
    _kill_other_thread_soon(signal.SIGUSR1)  # while the main thread waits
    assert signals.wait(usr1_sets, 30.0)  # a bare Event.wait(30) sleeps the 30 s out: False


def test_wait_without_a_timeout_returns_once_set(usr1_sets: threading.Event) -> None:
    _kill_other_thread_soon(signal.SIGUSR1)
    assert signals.wait(usr1_sets)


def test_wait_times_out_unset() -> None:
    assert not signals.wait(threading.Event(), 0.3)


def test_get_sees_the_handlers_item_and_keeps_timeouts() -> None:
    items: queue.SimpleQueue[str] = queue.SimpleQueue()
    before = signal.signal(signal.SIGUSR1, lambda *_: items.put("signal"))
    try:
        _kill_other_thread_soon(signal.SIGUSR1)
        assert signals.get(items, 30.0) == "signal"
        with pytest.raises(queue.Empty):
            signals.get(items, 0.3)
        items.put("ready")
        assert signals.get(items, 0.0) == "ready"  # a zero timeout still takes what is there
    finally:
        signal.signal(signal.SIGUSR1, before)


def _other_threads(pid: int) -> list[int]:
    return sorted(int(t) for t in os.listdir(f"/proc/{pid}/task") if int(t) != pid)


def _sigint_to_a_zenoh_thread(proc: Proc) -> None:
    pid = proc.popen.pid
    tids = _other_threads(pid)
    assert tids, "the process has no thread but its main one"
    libc = ctypes.CDLL(None, use_errno=True)
    assert libc.syscall(_TGKILL, pid, tids[-1], signal.SIGINT) == 0, os.strerror(ctypes.get_errno())


def _exits(proc: Proc, timeout_s: float = 15.0) -> int | None:
    try:
        return proc.popen.wait(timeout_s)
    except subprocess.TimeoutExpired:
        return None


live = pytest.mark.skipif(
    _TGKILL is None or not Path("/proc/self/task").exists(),
    reason="needs Linux tgkill on x86_64 or aarch64",
)


@pytest.mark.integration
@live
def test_uav_router_stops_on_a_sigint_taken_by_a_zenoh_thread() -> None:
    port = free_port()
    router = Proc([*UAV, "router", "--listen", endpoint(port), "--no-multicast"])
    try:
        router.wait_for("listening on")
        _sigint_to_a_zenoh_thread(router)
        assert _exits(router) == 0, "\n".join(router.lines[-20:])
        router.wait_for("router stopped")
    finally:
        router.stop()


@pytest.mark.integration
@live
def test_uav_ls_watch_stops_on_a_sigint_taken_by_a_zenoh_thread() -> None:
    port = free_port()
    router = Proc([*UAV, "router", "--listen", endpoint(port), "--no-multicast"])
    watch: Proc | None = None
    try:
        router.wait_for("listening on")
        watch = Proc([*UAV, "ls", "--watch", "--connect", endpoint(port), "--no-multicast"])
        watch.wait_for("fleet")
        _sigint_to_a_zenoh_thread(watch)
        assert _exits(watch) == 0, "\n".join(watch.lines[-20:])
    finally:
        if watch is not None:
            watch.stop()
        router.stop()
