"""The offline-transfer study (paper figure 5): hover-trained CQL and ADV-CQL fine-tuned on HoverDownfall.

Each algorithm is trained on the hover data, then trained on from that model with the
HoverDownfall data; the policy (actor) loss of the fine-tuning, mean +- std over seeds, is
the figure. Runs: ``OUT/pretrain/<algo>/seed-<s>`` and ``OUT/finetune/<algo>/seed-<s>``;
finished ones are reused.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from droneoffline.train import RunConfig, train


def _finished(run: Path, steps: int) -> bool:
    state = run / "state.json"
    return state.exists() and int(json.loads(state.read_text())["step"]) >= steps


def run_transfer(
    out: Path,
    *,
    algos: tuple[str, ...] = ("cql", "adv-cql"),
    seeds: tuple[int, ...] = (0,),
    source: str = "hover-expert-v0",
    target: str = "hover_downfall-expert-v0",
    pretrain_steps: int = 10_000,
    finetune_steps: int = 5_000,
    eval_every: int = 500,
    eval_episodes: int = 3,
    on_run: Callable[[str], None] | None = None,
) -> list[Path]:
    """Pre-train on ``source``, fine-tune on ``target``; the fine-tuning run directories."""
    finetuned = []
    for algo in algos:
        for seed in seeds:
            pre = out / "pretrain" / algo / f"seed-{seed}"
            if not _finished(pre, pretrain_steps):
                cfg = RunConfig.resolve(
                    algo,
                    source,
                    seed=seed,
                    steps=pretrain_steps,
                    eval_every=eval_every,
                    eval_episodes=eval_episodes,
                )
                train(cfg, pre, resume=(pre / "state.json").exists())
            if on_run:
                on_run(f"pre-trained {algo} seed {seed} on {source}")
            fine = out / "finetune" / algo / f"seed-{seed}"
            if not _finished(fine, finetune_steps):
                cfg = RunConfig.resolve(
                    algo,
                    target,
                    seed=seed,
                    steps=finetune_steps,
                    eval_every=eval_every,
                    eval_episodes=eval_episodes,
                    init_from=str(pre),
                )
                train(cfg, fine, resume=(fine / "state.json").exists())
            if on_run:
                on_run(f"fine-tuned {algo} seed {seed} on {target}")
            finetuned.append(fine)
    return finetuned


def plot_transfer(runs: list[Path], path: Path) -> Path:
    """Policy loss (the actor's) against fine-tuning updates, mean +- std over seeds per algorithm."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for run in runs:
        algo = json.loads((run / "config.json").read_text())["algo"]
        with (run / "metrics.csv").open() as f:
            rows = [r for r in csv.DictReader(f) if r.get("actor_loss")]
        curves.setdefault(algo, []).append(
            (np.array([int(r["step"]) for r in rows]), np.array([float(r["actor_loss"]) for r in rows]))
        )
    fig, ax = plt.subplots(figsize=(6, 4))
    for algo, series in sorted(curves.items()):
        n = min(len(s) for s, _ in series)
        steps, losses = series[0][0][:n], np.array([loss[:n] for _, loss in series])
        colour = {"cql": "tab:blue", "adv-cql": "tab:red"}.get(algo)
        ax.plot(
            steps,
            losses.mean(0),
            color=colour,
            label=f"{algo} ({len(series)} seed{'s' if len(series) > 1 else ''})",
        )
        ax.fill_between(
            steps, losses.mean(0) - losses.std(0), losses.mean(0) + losses.std(0), color=colour, alpha=0.2
        )
    ax.set(xlabel="fine-tuning updates on HoverDownfall", ylabel="policy loss", title="Offline transfer")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
