"""A farm on a real network for the network tests: hosts in Linux network namespaces.

One farm per test module (starting a dozen processes costs seconds): each test injects
its fault into it and checks every invariant over the commands of its own window. A
mission keeper keeps the fleet flying circle missions between the faults. Without root
or namespaces the tests are skipped, saying why; whatever happens, the farm's processes
are stopped and its namespaces deleted, and namespaces a killed run left are swept first.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from net.farms import SPEC, make_farm

from vehicles.bench.farm import Farm


@pytest.fixture(scope="module")
def farm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Farm]:
    yield from make_farm(SPEC, tmp_path_factory.mktemp("farm"))
