"""The benchmark program runs and prints its JSON (a smoke test of the program, not a timing assertion)."""

from __future__ import annotations

import json

import pytest

from g1stack.hw_drivers.codecs import bench


def test_bench_prints_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(["--iterations", "20"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["iterations"] == 20
    assert report["period_us"] == 2000.0
    for path in ("lowcmd_encode_crc", "lowstate_decode_check"):
        result = report["results"][path]
        assert 0 < result["median_us"] <= result["p99_us"]
        assert result["median_fraction_of_period"] == pytest.approx(result["median_us"] / 2000, abs=1e-4)
