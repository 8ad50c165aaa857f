"""Performance targets of SPEC section 7, run with ``make test-slow`` (benchmarks, not timed tests)."""

from __future__ import annotations

import pytest

from droneoffline.bench import bench_collect, bench_env


@pytest.mark.slow
def test_hover_env_reaches_twelve_thousand_control_steps_per_second() -> None:
    result = bench_env("hover", steps=20_000)
    assert result["control_steps_per_s"] >= 12_000, result


@pytest.mark.slow
def test_collection_into_minari_reaches_ten_thousand_transitions_per_second() -> None:
    result = bench_collect("hover", episodes=200, workers=2)
    assert result["transitions_per_s"] >= 10_000, result
