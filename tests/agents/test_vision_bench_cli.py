"""``uav bench vision --quick --json`` runs and its output parses (no time is asserted)."""

from __future__ import annotations

import argparse
import json

import pytest

from agents.bench import vision as vision_bench


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="uav bench")
    sub = parser.add_subparsers(dest="bench_command", required=True)
    vision_bench.add_parser(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


def test_quick_json_parses(capsys: pytest.CaptureFixture[str]) -> None:
    assert _cli(["vision", "--quick", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["rows"]
    assert {(r["width"], r["height"]) for r in rows} == set(vision_bench.RESOLUTIONS)
    assert {r["algorithm"] for r in rows} == set(vision_bench.ALGORITHMS)
    assert len(rows) == len(vision_bench.RESOLUTIONS) * len(vision_bench.ALGORITHMS)
    for r in rows:
        assert set(r) == {"algorithm", "width", "height", "fps", "cpu_fps"}
        assert r["fps"] > 0
        assert r["cpu_fps"] > 0


def test_function_and_table_without_data(tmp_path: pytest.TempPathFactory) -> None:
    rows, kind = vision_bench.run_benchmark(quick=True, data_dir=tmp_path, resolutions=[(160, 120)])  # type: ignore[arg-type]
    assert kind == "synthetic"
    assert len(rows) == len(vision_bench.ALGORITHMS)
    table = vision_bench.format_table(rows)
    assert "croprow_default_centre" in vision_bench.format_table(rows, cpu=True)
    assert "160x120" in table
    assert "gndvi/base" in table
    with pytest.raises(ValueError, match="unknown algorithm"):
        vision_bench.run_benchmark(quick=True, resolutions=[(160, 120)], algorithms=["nope"])
