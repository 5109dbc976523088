"""BandPairs: a NIR frame gets the red frame of its own capture, or none."""

from __future__ import annotations

import threading
from typing import Any

import cv2
import numpy as np

from agents.camera.devices import open_source
from agents.camera.health import CameraHealth
from agents.camera.pair import BandPairs
from agents.camera.source import U8, Frame, LiveSource, parse_spec


class Band(LiveSource):
    """A live source fed by the test: items are capture times ("-": no clock)."""

    def __init__(self, depth: int = 8) -> None:
        super().__init__(parse_spec(f"zenoh:1/red?depth={depth}"), 0.0)

    def _decode(self, item: Any) -> tuple[U8, dict[str, Any]]:
        image = np.full((4, 4, 3), 7, np.uint8)
        return image, {"time_boot_s": None if item == "-" else item}

    def put(self, *times: float | str) -> None:
        for t in times:
            self.buffer.put(t)


def nir(t: float | None) -> Frame:
    return Frame(image=np.zeros((4, 4, 3), np.uint8), capture_s=0.0, seq=1, source="nir",
                 time_boot_s=t)  # fmt: skip


def test_pairs_by_capture_time_not_arrival() -> None:
    band = Band()
    pairs = BandPairs(CameraHealth(band), wait_s=0.05)
    band.put(1.0, 1.1, 1.2)
    pairs.collect()
    got = pairs.match(nir(1.1))
    assert got is not None
    assert got.time_boot_s == 1.1  # not the newest (1.2)
    assert pairs.match(nir(1.05)) is None  # a capture with no red frame: none, at once
    band.put("-")
    newest = pairs.match(nir(1.3))  # a band without a clock: its newest frame
    assert newest is not None
    assert newest.time_boot_s is None


def test_waits_for_a_pair_still_on_its_way() -> None:
    band = Band()
    pairs = BandPairs(CameraHealth(band), wait_s=5.0)
    band.put(2.0)
    timer = threading.Timer(0.05, band.put, args=(2.1,))
    timer.start()
    try:
        got = pairs.match(nir(2.1))
    finally:
        timer.join()
    assert got is not None
    assert got.time_boot_s == 2.1
    short = BandPairs(CameraHealth(Band()), wait_s=0.01)
    assert short.match(nir(3.0)) is None  # never came: the wait ends


def test_files_pair_in_order(tmp_path: Any) -> None:
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i}.png"), np.full((4, 4, 3), i * 10, np.uint8))
    pairs = BandPairs(CameraHealth(open_source(f"folder:{tmp_path}")))
    assert not pairs.live
    values = []
    for _ in range(3):
        got = pairs.match(nir(None))
        assert got is not None
        values.append(int(got.image[0, 0, 0]))
    assert values == [0, 10, 20]
