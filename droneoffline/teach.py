"""Train a SAC teacher online with d3rlpy, evaluating it as it goes; ``sac:PATH`` loads the result."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from droneoffline import envs
from droneoffline.algos.presets import get_preset, sac_config
from droneoffline.data.reference import reference_scores
from droneoffline.train import evaluate_algo

EVAL_SEED = 6_000_000


def teach(
    task: str,
    steps: int,
    out: Path,
    *,
    seed: int = 0,
    preset: str = "cpu",
    eval_every: int = 5000,
    eval_episodes: int = 5,
    device: str = "cpu",
    on_eval: Callable[[int, dict[str, float]], None] | None = None,
    on_step: Callable[[int], None] | None = None,
) -> Path:
    """SAC online on ``task`` for ``steps`` environment steps; writes ``out/teacher.d3`` and returns it."""
    import d3rlpy  # noqa: PLC0415
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    name = envs.task_name(task)
    cfg = get_preset(preset)
    out.mkdir(parents=True, exist_ok=True)
    env = envs.make(name)
    env.reset(seed=seed)
    d3rlpy.seed(seed)
    sac = sac_config(cfg).create(device=device)
    buffer = d3rlpy.dataset.create_fifo_replay_buffer(limit=steps, env=env)
    refs = reference_scores(name)
    history: list[dict[str, float]] = []

    def evaluate(step: int) -> None:
        result = evaluate_algo(sac, name, refs, eval_episodes, EVAL_SEED)
        row = {"step": step, **{k: result[k] for k in ("mean_return", "success_rate", "normalized_score")}}
        history.append(row)
        if on_eval:
            on_eval(step, row)
        save(step)

    def save(step: int) -> None:
        tmp = out / "teacher.d3.part"
        sac.save(str(tmp))
        os.replace(tmp, out / "teacher.d3")
        (out / "teacher.json").write_text(
            json.dumps(
                {"task": name, "steps": step, "preset": preset, "seed": seed, "evaluations": history},
                indent=2,
            )
        )

    def callback(algo: Any, epoch: int, total_step: int) -> None:
        if on_step:
            on_step(total_step)
        if total_step % eval_every == 0 or total_step == steps:
            evaluate(total_step)

    sac.fit_online(
        env,
        buffer,
        n_steps=steps,
        n_steps_per_epoch=max(eval_every, 1),
        update_start_step=min(1000, steps // 10),
        random_steps=min(1000, steps // 10),
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
        show_progress=False,
        callback=callback,
        save_interval=10**9,
    )
    env.close()
    if not history or history[-1]["step"] != steps:
        evaluate(steps)
    return out / "teacher.d3"
