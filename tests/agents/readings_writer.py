"""Writes readings forever, printing each seq once it is committed (killed by the test)."""

from __future__ import annotations

import sys

from agents.ndvi.readings import ReadingStore
from fabric.messages import NdviReading

store = ReadingStore(sys.argv[1])
seq = 0
while True:
    store.add(NdviReading(vehicle="1", seq=seq, mean=seq / 1000.0))
    print(seq, flush=True)
    seq += 1
