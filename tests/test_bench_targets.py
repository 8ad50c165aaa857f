"""Performance targets of SPEC section 7, run with ``make test-slow`` (benchmarks, not timed tests)."""

from __future__ import annotations

import pytest

from droneoffline.bench import bench_env


@pytest.mark.slow
def test_hover_env_reaches_twelve_thousand_control_steps_per_second() -> None:
    result = bench_env("hover", steps=20_000)
    assert result["control_steps_per_s"] >= 12_000, result
