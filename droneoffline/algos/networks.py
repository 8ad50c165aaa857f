"""The network sizes and batch sizes of the presets, shared by every algorithm's declaration
(``long`` trains the cpu networks for longer)."""

from __future__ import annotations

#: Hidden layers per preset: the paper's 2 x 1024, and 2 x 256 for a CPU.
HIDDEN_UNITS: dict[str, tuple[int, ...]] = {"cpu": (256, 256), "long": (256, 256), "paper": (1024, 1024)}
#: Batch size per preset.
BATCH_SIZE: dict[str, int] = {"cpu": 256, "long": 256, "paper": 1024}


def network(preset: str) -> dict[str, object]:
    """A preset's hidden layers and batch size, as an algorithm's preset declares them."""
    return {"hidden_units": HIDDEN_UNITS[preset], "batch_size": BATCH_SIZE[preset]}
