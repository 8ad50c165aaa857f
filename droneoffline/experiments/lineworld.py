"""Lineworld (paper section 4, figure 1): a sub-optimal dataset slows an agent down.

A deterministic chain of ``n`` states. From state s, *right* moves to s+1 and pays +1 (the
episode ends on reaching the last state); *left* pays -1 and ends the episode. The optimal
return is ``n - 1``. Two tabular Q-learners (learning rate 1, fitted on all their data
after every iteration):

- **online**: no data at start; every iteration it plays one exploring episode and adds it
  to its data.
- **offline**: starts from a dataset of the always-left policy (one transition per state)
  and acts conservatively, as offline RL does: actions absent from its data are valued at
  ``-2``, below anything seen, so it follows the dataset's left. For its first 20
  iterations it only learns from the dataset; after that it collects one exploring
  episode every ``collect_every`` iterations.

Exploring episodes take, in each state, an action the agent has not tried there itself
(at random among them), and the greedy action once it has tried them all.

Each iteration ends with a greedy evaluation episode (ties go left); its return is the
curve, and ``optimal - return`` summed over iterations is the regret.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LEFT, RIGHT = 0, 1


@dataclass(frozen=True)
class LineworldConfig:
    iterations: int = 600
    gamma: float = 0.99
    warmup: int = 20
    collect_every: int = 2
    unseen_value: float = -2.0


def _step(n: int, s: int, a: int) -> tuple[int, float, bool]:
    if a == LEFT:
        return s, -1.0, True
    return s + 1, 1.0, s + 1 == n - 1


def _episode(
    n: int, q: np.ndarray, rng: np.random.Generator | None, tried: dict[int, set[int]] | None = None
) -> tuple[float, list]:
    """One episode from state 0.

    Greedy (ties left) if ``rng`` is None. Otherwise exploring: in a state where the agent
    has not itself tried every action, one of those it has not tried, at random; elsewhere
    the greedy action.
    """
    s, total, transitions = 0, 0.0, []
    for _ in range(n):
        untried = [a for a in (LEFT, RIGHT) if tried is not None and a not in tried.get(s, set())]
        if rng is not None and untried:
            a = untried[int(rng.integers(len(untried)))]
        else:
            a = RIGHT if q[s, RIGHT] > q[s, LEFT] else LEFT
        s2, r, done = _step(n, s, a)
        transitions.append((s, a, r, s2, done))
        total += r
        s = s2
        if done:
            break
    return total, transitions


def _fit(n: int, data: set, cfg: LineworldConfig, unseen: float) -> np.ndarray:
    """Exact Q-values on the data (learning rate 1); state-actions without data are ``unseen``.

    Along a chain, one pass from the last state down is a full Q-iteration.
    """
    q = np.full((n, 2), unseen)
    q[n - 1] = 0.0
    for s, a, r, s2, done in sorted(data, key=lambda t: -t[0]):
        q[s, a] = r if done else r + cfg.gamma * q[s2].max()
    return q


def run_agent(n: int, agent: str, seed: int, cfg: LineworldConfig | None = None) -> np.ndarray:
    """Greedy evaluation return after every iteration, for ``agent`` in {"online", "offline"}.

    Both explore the same way when they collect: an action they have not tried themselves
    in that state, if any, else their greedy action. They differ in their data at the
    start and in how often they collect; the offline agent's values are conservative.
    """
    cfg = cfg or LineworldConfig()
    rng = np.random.default_rng(seed)
    if agent == "online":
        data: set = set()
        unseen = 0.0
    elif agent == "offline":
        data = {(s, LEFT, -1.0, s, True) for s in range(n - 1)}
        unseen = cfg.unseen_value
    else:
        raise ValueError(f"unknown agent {agent!r}; valid: online, offline")
    q = _fit(n, data, cfg, unseen)
    tried: dict[int, set[int]] = {}
    returns = np.empty(cfg.iterations)
    for i in range(cfg.iterations):
        collects = agent == "online" or (i >= cfg.warmup and (i - cfg.warmup) % cfg.collect_every == 0)
        if collects:
            _, transitions = _episode(n, q, rng, tried)
            data.update(transitions)
            for state, action, *_ in transitions:
                tried.setdefault(state, set()).add(action)
            q = _fit(n, data, cfg, unseen)
        returns[i], _ = _episode(n, q, None)
    return returns


def study(
    states: list[int], seeds: int = 5, cfg: LineworldConfig = LineworldConfig(), curve_states: int = 200
) -> dict[str, np.ndarray]:
    """Return curves in the ``curve_states`` chain and average regret against the number of states."""
    curves = {
        a: np.array([run_agent(curve_states, a, s, cfg) for s in range(seeds)]) for a in ("online", "offline")
    }
    regret = {
        a: np.array([[np.mean((n - 1) - run_agent(n, a, s, cfg)) for s in range(seeds)] for n in states])
        for a in ("online", "offline")
    }
    return {
        "states": np.array(states),
        "online_curve": curves["online"],
        "offline_curve": curves["offline"],
        "online_regret": regret["online"],
        "offline_regret": regret["offline"],
    }


def write_outputs(result: dict[str, np.ndarray], out: Path, curve_states: int = 200) -> list[Path]:
    """Two PNG figures and a CSV of everything plotted."""
    import matplotlib  # noqa: PLC0415  (matplotlib: slow to import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: slow to import)

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for agent, colour, label in (
        ("online", "tab:blue", "no dataset (online)"),
        ("offline", "tab:red", "sub-optimal dataset (offline)"),
    ):
        c = result[f"{agent}_curve"]
        x = np.arange(1, c.shape[1] + 1)
        ax.plot(x, c.mean(0), color=colour, label=label)
        ax.fill_between(x, c.mean(0) - c.std(0), c.mean(0) + c.std(0), color=colour, alpha=0.2)
    ax.axhline(curve_states - 1, color="grey", ls="--", lw=1, label="optimal")
    ax.set(xlabel="iteration", ylabel="return (greedy)", title=f"Lineworld, {curve_states} states")
    ax.legend(loc="lower right")
    fig.tight_layout()
    paths.append(out / "lineworld_returns.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for agent, colour in (("online", "tab:blue"), ("offline", "tab:red")):
        r = result[f"{agent}_regret"]
        ax.errorbar(
            result["states"], r.mean(1), yerr=r.std(1), color=colour, marker="o", capsize=3, label=agent
        )
    ax.set(xlabel="number of states", ylabel="average regret per iteration", title="Lineworld regret")
    ax.legend()
    fig.tight_layout()
    paths.append(out / "lineworld_regret.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    paths.append(out / "lineworld.csv")
    with paths[-1].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["kind", "agent", "x", "mean", "std"])
        for agent in ("online", "offline"):
            c = result[f"{agent}_curve"]
            for i in range(c.shape[1]):
                w.writerow(["return", agent, i + 1, c[:, i].mean(), c[:, i].std()])
            for n, row in zip(result["states"], result[f"{agent}_regret"], strict=True):
                w.writerow(["regret", agent, int(n), row.mean(), row.std()])
    return paths
