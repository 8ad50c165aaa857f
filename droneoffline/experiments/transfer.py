"""The offline-transfer study (paper figure 5): CQL and ADV-CQL pre-trained on one task's data and
fine-tuned on a shifted task's (HoverDownfall by default, or data flown in a scenario).

Each algorithm is trained on the hover data, then trained on from that model with the
HoverDownfall data; the policy (actor) loss of the fine-tuning, mean +- std over seeds, is
the figure. Beside it, the baseline that says what the pre-training buys: the same algorithm
trained on the HoverDownfall data from scratch, for as many updates as the fine-tuning.
Runs: ``OUT/pretrain/<algo>/seed-<s>``, ``OUT/finetune/<algo>/seed-<s>`` and
``OUT/scratch/<algo>/seed-<s>``;
each ends with its final model evaluated (as a sweep's runs do), which makes it finished:
finished ones are reused, and ``droneoffline keep`` copies them. ``say`` hears each run's
start (and where it resumes from), each evaluation and each end.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from droneoffline.algos.registry import FINAL_EPISODES
from droneoffline.errors import DroneOfflineError
from droneoffline.evaluate import evaluate_run, save_evaluation, scenario_evaluations
from droneoffline.experiments.sweep import finished
from droneoffline.runs import RunConfig, checkpoint_dir, saved_step
from droneoffline.train import train_or_resume


def run_transfer(
    out: Path,
    *,
    algos: tuple[str, ...] = ("cql", "adv-cql"),
    seeds: tuple[int, ...] = (0,),
    source: str = "hover-expert-v0",
    target: str = "hover_downfall-expert-v0",
    pretrain_steps: int = 10_000,
    finetune_steps: int = 5_000,
    scratch_steps: int | None = None,
    eval_every: int = 500,
    eval_episodes: int = 3,
    final_episodes: int = FINAL_EPISODES,
    arms: str = "all",
    say: Callable[[str], None] | None = None,
) -> list[Path]:
    """Pre-train on ``source``, fine-tune on ``target``, and train on ``target`` from scratch
    (``arms``: ``all``, ``transfer`` for the first two alone, ``scratch`` for the last alone;
    ``scratch_steps`` its updates, by default as many as the fine-tuning's);
    the fine-tuning and from-scratch run directories. Where ``target`` was flown in a
    dynamics-shift scenario, the pre-trained model is flown in it too (zero-shot, its final
    evaluation's episodes), before the fine-tuning."""

    def tell(line: str) -> None:
        if say:
            say(line)

    def run(algo: str, dataset: str, seed: int, steps: int, run_dir: Path, *, init_from: str = "") -> None:
        name = f"{run_dir.parent.parent.name}/{algo}/seed-{seed}"
        if finished(run_dir, steps, final_episodes):
            tell(f"  {name}: finished earlier")
            return
        if not finished(run_dir, steps):
            cfg = RunConfig.resolve(
                algo,
                dataset,
                seed=seed,
                steps=steps,
                eval_every=eval_every,
                eval_episodes=eval_episodes,
                init_from=init_from,
            )
            start = saved_step(run_dir) if checkpoint_dir(run_dir) is not None else 0  # 0: a new run
            tell(f"  {name} on {dataset}: " + (f"resumes from update {start:,}" if start else "starts"))

            def progress(step: int, last: dict[str, float]) -> None:
                if step % eval_every == 0 or step == steps:
                    score = last.get("normalized_score")
                    shown = "" if score is None else f", normalised score {score:.1f}"
                    tell(f"  {name}: update {step:,} of {steps:,}{shown}")

            train_or_resume(cfg, run_dir, on_step=progress)
        if final_episodes:
            evaluation = evaluate_run(run_dir, final_episodes)
            save_evaluation(run_dir, evaluation)
            score = evaluation.get("normalized_score")
            shown = "" if score is None else f", normalised score {score:.1f}"
            tell(f"  {name}: finished, {final_episodes} episodes of the final model{shown}")

    scratch_steps = finetune_steps if scratch_steps is None else scratch_steps
    steps_of = {"pretrain": pretrain_steps, "finetune": finetune_steps, "scratch": scratch_steps}
    _check_study(
        out,
        algos=algos,
        seeds=seeds,
        arms=arms,
        data=(source, target),
        steps_of=steps_of,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
    )
    shift = RunConfig.resolve(
        algos[0], target, seed=seeds[0], steps=finetune_steps, eval_every=eval_every
    ).scenario

    def zero_shot(pre: Path) -> None:
        """The pre-trained model flown in the target's scenario, once."""
        if (
            shift is None
            or not final_episodes
            or shift in scenario_evaluations(pre, pretrain_steps, final_episodes)
        ):
            return
        evaluation = evaluate_run(pre, final_episodes, scenario=shift)
        save_evaluation(pre, evaluation)
        tell(
            f"  pretrain/{pre.parent.name}/{pre.name}: zero-shot in {shift}, "
            f"normalised score {evaluation['normalized_score']:.1f}"
        )

    made = []
    for algo in algos:
        for seed in seeds:
            if arms != "scratch":
                pre = out / "pretrain" / algo / f"seed-{seed}"
                run(algo, source, seed, pretrain_steps, pre)
                zero_shot(pre)
                fine = out / "finetune" / algo / f"seed-{seed}"
                run(algo, target, seed, finetune_steps, fine, init_from=str(pre))
                made.append(fine)
            if arms != "transfer":
                scratch = out / "scratch" / algo / f"seed-{seed}"
                run(algo, target, seed, scratch_steps, scratch)
                made.append(scratch)
    return made


def _check_study(
    out: Path,
    *,
    algos: tuple[str, ...],
    seeds: tuple[int, ...],
    arms: str,
    data: tuple[str, str],
    steps_of: dict[str, int],
    eval_every: int,
    eval_episodes: int,
) -> None:
    """Every name and setting, and every run folder the study would reuse, checked before the
    first run starts; ``data`` is the source and the target."""
    if not algos:
        raise DroneOfflineError("no algorithms: give --algos, e.g. cql,adv-cql")
    if arms not in ARMS:
        raise DroneOfflineError(f"unknown --arms {arms!r}; valid: {', '.join(ARMS)}")
    if steps_of["scratch"] < 1:
        raise DroneOfflineError(f"--scratch-steps {steps_of['scratch']}: give at least 1 update")
    source, target = data
    for algo in algos:
        RunConfig.resolve(algo, source, seed=seeds[0], steps=steps_of["pretrain"], eval_every=eval_every)
    for run_dir, algo, dataset, init_from in _planned(out, algos, seeds, arms, source=source, target=target):
        if (run_dir / "config.json").is_file():
            from droneoffline.runs import load_config  # noqa: PLC0415  (only where a run is there)

            saved = load_config(run_dir)
            _refuse_another_studys_run(run_dir, saved, algo, dataset, init_from)
            _refuse_another_schedule(
                run_dir, saved, steps_of[run_dir.parent.parent.name], eval_every, eval_episodes
            )


def _planned(
    out: Path, algos: tuple[str, ...], seeds: tuple[int, ...], arms: str, *, source: str, target: str
) -> list[tuple[Path, str, str, str]]:
    """Each run the study makes: its folder, algorithm, dataset and the model it starts from."""
    planned = []
    for algo in algos:
        for seed in seeds:
            if arms != "scratch":
                pre = out / "pretrain" / algo / f"seed-{seed}"
                planned += [
                    (pre, algo, source, ""),
                    (out / "finetune" / algo / f"seed-{seed}", algo, target, str(pre)),
                ]
            if arms != "transfer":
                planned.append((out / "scratch" / algo / f"seed-{seed}", algo, target, ""))
    return planned


def _refuse_another_studys_run(
    run_dir: Path, saved: RunConfig, algo: str, dataset: str, init_from: str
) -> None:
    """One line, before anything runs, where ``run_dir`` holds (``saved``) a run of another algorithm,
    dataset or starting model: reused or resumed, it would stand in the study for this one."""
    from droneoffline.data import parse_dataset_id  # noqa: PLC0415  (ids only)

    same_start = (saved.init_from or "") == init_from or (
        bool(saved.init_from)
        and bool(init_from)
        and Path(saved.init_from).resolve() == Path(init_from).resolve()
    )
    if (
        saved.algo != algo
        or parse_dataset_id(saved.dataset).full != parse_dataset_id(dataset).full
        or not same_start
    ):
        raise DroneOfflineError(
            f"{run_dir} holds a run of {saved.algo} on {saved.dataset}"
            + (f" from {saved.init_from}" if saved.init_from else "")
            + f", not of {algo} on {dataset}: give another --out for this study (nothing was run)"
        )


def _refuse_another_schedule(
    run_dir: Path, saved: RunConfig, steps: int, eval_every: int, eval_episodes: int
) -> None:
    """One line, before anything runs, where ``run_dir`` holds a run of another length or
    evaluation schedule: a run resumes with its own saved settings, so the new ones would be
    silently ignored (or a finished run reused as if it had them)."""
    have = (saved.steps, saved.eval_every, saved.eval_episodes)
    if have != (steps, eval_every, eval_episodes):
        raise DroneOfflineError(
            f"{run_dir} holds a run of {saved.steps:,} updates evaluated every {saved.eval_every:,} "
            f"on {saved.eval_episodes} episodes, not {steps:,} every {eval_every:,} on "
            f"{eval_episodes}: give the same settings, or another --out (nothing was run)"
        )


#: ``droneoffline transfer``'s defaults, by option name (the page's commands name the others).
DEFAULTS: dict[str, str | int] = {
    "source": "hover-expert-v0",
    "pretrain-steps": 10_000,
    "steps": 5_000,
    "eval-every": 500,
    "eval-episodes": 3,
}

#: Which runs ``transfer --arms`` makes: all, the pre-training and fine-tuning, or the
#: from-scratch baseline alone.
ARMS = ("all", "transfer", "scratch")


def metric_series(run: Path, column: str) -> tuple[np.ndarray, np.ndarray]:
    """A run's ``column`` against its update steps, from the rows of metrics.csv that have it."""
    with (run / "metrics.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r.get(column)]
    return np.array([int(r["step"]) for r in rows]), np.array([float(r[column]) for r in rows])


def _zero_shot_scores(finetuned: list[Path]) -> list[float]:
    """The pre-trained models' scores flown zero-shot in the fine-tuning data's scenario (their
    saved evaluations, ``pretrain/<algo>/seed-N`` beside ``finetune/``); none for a task target."""
    from droneoffline.experiments.transfer_page import final_evaluation  # noqa: PLC0415  (the page reads the same)

    scores = []
    for run in finetuned:
        scenario = json.loads((run / "config.json").read_text()).get("scenario")
        pre = run.parent.parent.parent / "pretrain" / run.parent.name / run.name
        evaluation = final_evaluation(pre, scenario) if scenario else None
        if evaluation:
            scores.append(float(evaluation["normalized_score"]))
    return scores


def plot_transfer(runs: list[Path], path: Path) -> Path:
    """Fine-tuning on the target data, mean +- std over seeds per algorithm: the policy (actor)
    loss against updates (the paper's figure 5) and, beside it, the normalised score; runs from
    scratch (``scratch/<algo>/seed-N``) dashed beside them."""
    import matplotlib  # noqa: PLC0415  (matplotlib: slow to import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: slow to import)

    groups: dict[tuple[str, bool], list[Path]] = {}
    targets = set()
    for run in runs:
        cfg = json.loads((run / "config.json").read_text())
        targets.add(cfg["dataset"])
        groups.setdefault((cfg["algo"], run.parent.parent.name == "scratch"), []).append(run)
    target = ", ".join(sorted(targets))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    panels = (("actor_loss", "policy loss"), ("normalized_score", "normalised score"))
    for ax, (column, label) in zip(axes, panels, strict=True):
        for (algo, scratch), members in sorted(groups.items()):
            series = [metric_series(run, column) for run in members]
            n = min(len(steps) for steps, _ in series)
            if n == 0:
                continue
            steps, values = series[0][0][:n], np.array([v[:n] for _, v in series])
            colour = {"cql": "tab:blue", "adv-cql": "tab:red"}.get(algo)
            mean, std = values.mean(0), values.std(0)
            seeds = f"{len(series)} seed{'s' if len(series) > 1 else ''}"
            name = f"{algo} from scratch" if scratch else f"{algo} fine-tuned"
            style = {"linestyle": "--", "marker": "s"} if scratch else {"marker": "o"}
            ax.plot(steps, mean, color=colour, markersize=3, label=f"{name} ({seeds})", **style)
            ax.fill_between(steps, mean - std, mean + std, color=colour, alpha=0.1 if scratch else 0.2)
            zero = [] if scratch or column != "normalized_score" else _zero_shot_scores(members)
            if zero:  # where the fine-tuning starts: the pre-trained model in the target's scenario
                ax.errorbar(
                    [0],
                    [np.mean(zero)],
                    yerr=[np.std(zero)],
                    color=colour,
                    marker="*",
                    markersize=10,
                    capsize=3,
                    linestyle="none",
                    label=f"{algo} pre-trained, zero-shot ({len(zero)})",
                )
        ax.set(xlabel=f"updates on {target}", ylabel=label)
        ax.grid(alpha=0.3)
    # one legend for both panels, under them (the score panel has every line and marker)
    handles, labels = axes[1].get_legend_handles_labels()
    rows = -(-len(labels) // 3)
    if labels:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), frameon=False)
    fig.suptitle(
        f"Offline transfer: pre-trained agents fine-tuned on {target},\nand trained there from scratch "
        "(dashed); mean +- std"
    )
    fig.tight_layout(rect=(0, 0.07 * rows, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
