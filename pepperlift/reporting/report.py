"""The results report: the paper's Table 1 beside ours, plots, and episode filmstrips."""

from __future__ import annotations

import csv
import platform
from pathlib import Path

import numpy as np
from PIL import Image

from pepperlift.core.io import atomic_write_bytes, csv_bytes
from pepperlift.core.sheets import SUCCESS_COLOUR, captioned_grid
from pepperlift.reporting.controls import controls, fmt, pooled_text, rl_over_cloning_text, scripted_text

#: The paper's Table 1 ("Best policy learning results", best of five runs):
#: representation -> algorithm -> (Avg. Reward, Avg. Task Success %).
PAPER_TABLE = {
    "pixels_320x240": {"ddpg": (2.000, 76.60), "td3": (2.100, 78.11)},
    "pixels_160x120": {"ddpg": (2.500, 80.09), "td3": (1.800, 78.34)},
    "pixels_80x60": {"ddpg": (1.600, 28.40), "td3": (2.500, 88.04)},
    "embeddings": {"ddpg": (0.003, 2.7e-5), "td3": (0.001, 1.8e-4)},
    "pca50": {"ddpg": (1.900, 11.33), "td3": (1.000, 57.80)},
    "rewards15": {"ddpg": (1.834, 97.04), "td3": (2.326, 96.78)},
}
PAPER_LABELS = {"pixels_320x240": "Pixels 320x240", "pixels_160x120": "Pixels 160x120",
                "pixels_80x60": "Pixels 80x60", "embeddings": "Image embeddings", "pca50": "PCA-based images",
                "rewards15": "Last 15 rewards", "pca50_rewards15": "PCA-based images + last 15 rewards"}
FIGURES = ("avg_reward", "avg_task_success_pct", "gt_success_rate", "predicted_success_rate", "disagreement_rate",
           "mean_episode_length")


def _stats(values: list[float]) -> dict:
    return {"mean": round(float(np.mean(values)), 6), "std": round(float(np.std(values)), 6),
            "min": round(float(np.min(values)), 6), "max": round(float(np.max(values)), 6)}


def best_run(runs: list[dict]) -> dict:
    """The best evaluation of a cell's seeds: highest ground-truth success, then avg. task success,
    then avg. reward; ties go to the lowest seed."""
    return max(runs, key=lambda e: (e["gt_success_rate"], e["avg_task_success_pct"], e["avg_reward"], -e["seed"]))


def seed_runs(records: list[dict], field: str, value: str, algorithm: str) -> list[dict]:
    """The records with ``record[field] == value`` of ``algorithm``, one per seed, in seed order."""
    runs = sorted((r for r in records if r[field] == value and r["algorithm"] == algorithm), key=lambda r: r["seed"])
    if not runs:
        raise ValueError(f"no result for {field} {value!r} x {algorithm}")
    return runs


def aggregate(evaluations: list[dict], algorithms, representations, scripted: dict | None = None,
              paper_protocol: list[dict] = ()) -> dict:
    """Per (representation, algorithm): mean/std over seeds, the best run, the controls (``scripted``: the
    scripted demonstrator's record; ``paper_protocol``: stage paper_protocol's records; :func:`controls`), the
    paper's figures."""
    cells = {}
    for rep in representations:
        for algo in algorithms:
            runs = seed_runs(evaluations, "representation", rep, algo)
            best = best_run(runs)
            paper = PAPER_TABLE.get(rep, {}).get(algo)
            cells[f"{algo}-{rep}"] = {
                "algorithm": algo, "representation": rep, "seeds": [e["seed"] for e in runs],
                "train_timesteps": sorted({e["train_timesteps"] for e in runs}),
                "paper_protocol": all(e["paper_protocol"] for e in runs),
                "deviations": sorted({d for e in runs for d in e["deviations"]}),
                "test_episodes": [e["episodes"] for e in runs],
                **{figure: _stats([e[figure] for e in runs]) for figure in FIGURES},
                "best": {"seed": best["seed"], **{figure: best[figure] for figure in FIGURES},
                         "gt_success_ci95": best["gt_success_ci95"]},
                "paper": ({"avg_reward": paper[0], "avg_task_success_pct": paper[1]} if paper else None),
                "controls": controls(runs, scripted, [r for r in paper_protocol
                                                      if (r["algorithm"], r["representation"]) == (algo, rep)]),
            }
    return cells


def table_markdown(cells: dict, algorithms, representations) -> str:
    """Rows = representation; per algorithm: ours (best run, then mean ± std over seeds) beside the paper."""
    header = ["State representation"]
    for algo in algorithms:
        name = algo.upper()
        header += [f"{name} avg. reward", f"{name} paper", f"{name} avg. task success %", f"{name} paper",
                   f"{name} GT success rate", f"{name} GT, all seeds: full / cloning only / paper protocol"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for rep in representations:
        row = [PAPER_LABELS.get(rep, rep)]
        for algo in algorithms:
            cell = cells[f"{algo}-{rep}"]
            mark = "" if cell["paper_protocol"] else " †"
            paper = cell["paper"] or {}
            for figure in ("avg_reward", "avg_task_success_pct", "gt_success_rate"):
                stats = cell[figure]
                interval = ""
                if figure == "gt_success_rate":
                    low, high = cell["best"]["gt_success_ci95"]
                    interval = f" [{fmt(low)}, {fmt(high)}]"
                row.append(f"{fmt(cell['best'][figure])}{interval} ({fmt(stats['mean'])} ± "
                           f"{fmt(stats['std'])}){mark}")
                if figure in ("avg_reward", "avg_task_success_pct"):
                    row.append(fmt(paper[figure]) if figure in paper else "–")
            row.append(" / ".join(pooled_text(cell["controls"].get(name))
                                  for name in ("full", "bc_only", "paper_protocol")))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def filmstrip(frames: list[np.ndarray], rewards: list[float], gt: list[bool], columns: int,
              seed: int) -> Image.Image:
    """One test episode (reset with ``seed``): each frame captioned with its step and predicted reward, GT where
    the ground truth held (the paper's Figs. 3-4)."""
    tiles = [(frames[0], f"seed {seed} start", (60, 60, 60))]
    for step, (frame, reward, success) in enumerate(zip(frames[1:], rewards, gt), start=1):
        tiles.append((frame, f"{step:02d} r={reward:.4f}{' GT' if success else ''}",
                      SUCCESS_COLOUR if success else (60, 60, 60)))
    return captioned_grid(tiles, columns, caption_height=14, text_offset=(3, 1))


def film_seeds(rows: list[dict]) -> dict[str, int]:
    """The episode seeds to film from a cell's test-episode rows (``reports/eval/<cell>.csv``): the first
    GT-successful and the first failed episode, each only where there is one."""
    seeds = {}
    for outcome, flag in (("success", "1"), ("failure", "0")):
        seed = next((int(row["seed"]) for row in rows if row["gt_success"] == flag), None)
        if seed is not None:
            seeds[outcome] = seed
    return seeds


def training_curve(plots: Path) -> list[tuple[int, float]]:
    """(timesteps, episode reward) per training episode from a cell's committed DVCLive plots folder
    (``reports/policies/<cell>/plots/metrics``: ``timesteps.tsv`` and ``train/episode_reward.tsv``)."""
    def column(name: str, field: str) -> dict[int, str]:
        with open(plots / name, newline="") as handle:
            return {int(row["step"]): row[field] for row in csv.DictReader(handle, delimiter="\t")}

    timesteps = column("timesteps.tsv", "timesteps")
    rewards = column("train/episode_reward.tsv", "episode_reward")
    if timesteps.keys() != rewards.keys():
        raise ValueError(f"{plots}: timesteps.tsv and train/episode_reward.tsv have different episodes")
    return [(int(float(timesteps[step])), float(rewards[step])) for step in sorted(timesteps)]


def _budget_label(cells: dict, algorithms, representation: str) -> str:
    """A tick label: the representation, its training budget(s) and seed count(s) over the algorithms."""
    steps = sorted({t for a in algorithms for t in cells[f"{a}-{representation}"]["train_timesteps"]})
    seeds = sorted({len(cells[f"{a}-{representation}"]["seeds"]) for a in algorithms})
    return (f"{representation}\n{'/'.join(f'{t:,}' for t in steps)} steps, "
            f"{'/'.join(map(str, seeds))} seed{'s' if seeds != [1] else ''}")


CONTROL_MARKERS = {"bc_only": ("v", "cloning only"), "paper_protocol": ("s", "paper protocol")}


def success_plot(cells: dict, algorithms, representations, path) -> None:
    """Left: average task success (%) by representation (bars: mean over seeds, error bars: std), the paper's
    figure as a black cross on each bar. Right: ground-truth success (%) over every seed's test episodes (bars,
    95 % Wilson interval), the controls on each bar (cloning only, paper protocol) and the scripted demonstrator
    as a dashed line. Each tick names the representation's budget and seed count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
    x = np.arange(len(representations))
    width = 0.8 / len(algorithms)
    ticks = [_budget_label(cells, algorithms, r) for r in representations]
    left, right = axes
    for i, algo in enumerate(algorithms):
        at = x + i * width
        row = [cells[f"{algo}-{r}"] for r in representations]
        left.bar(at, [c["avg_task_success_pct"]["mean"] for c in row], width,
                 yerr=[c["avg_task_success_pct"]["std"] for c in row], capsize=3, label=algo.upper())
        paper = [(a, c["paper"]["avg_task_success_pct"]) for a, c in zip(at, row) if c["paper"]]
        if paper:
            left.scatter(*zip(*paper), marker="x", color="black", zorder=3,
                         label="paper (Table 1)" if i == 0 else None)
        full = [c["controls"]["full"] for c in row]
        rates = np.array([f["gt_success_rate"] * 100 for f in full])
        low = rates - np.array([f["gt_success_ci95"][0] * 100 for f in full])
        high = np.array([f["gt_success_ci95"][1] * 100 for f in full]) - rates
        right.bar(at, rates, width, yerr=[low, high], capsize=3, label=f"{algo.upper()} (full setting)")
        for name, (marker, label) in CONTROL_MARKERS.items():
            points = [(a, c["controls"][name]["gt_success_rate"] * 100) for a, c in zip(at, row)
                      if name in c["controls"]]
            if points:
                right.scatter(*zip(*points), marker=marker, color="black", facecolor="white", zorder=3,
                              label=label if i == 0 else None)
    scripted = next((c["controls"]["scripted"] for c in cells.values() if "scripted" in c["controls"]), None)
    if scripted:
        right.axhline(scripted["gt_success_rate"] * 100, color="grey", linestyle="--",
                      label=f"scripted demonstrator ({scripted['episodes']} episodes)")
    for ax, title in ((left, "Avg. task success (%), predicted by the reward model"),
                      (right, "Ground-truth success (%), all seeds' test episodes")):
        ax.set_xticks(x + width * (len(algorithms) - 1) / 2, ticks, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.set_ylim(0, 128)  # room above 100 % for the legend
        ax.set_yticks(range(0, 101, 20))
        ax.legend(fontsize=7, loc="upper left", ncol=3)
    figure.tight_layout()
    save_png(figure, path)


def curves_plot(curves: dict[str, dict[str, list[tuple[int, float]]]], representations, path, title: str,
                xlabel: str) -> None:
    """One panel per representation: episode reward against ``xlabel`` for each algorithm (Fig. 2)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = 3
    rows = -(-len(representations) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(12, 3.2 * rows), squeeze=False)
    for ax, rep in zip(axes.flat, representations):
        for algo, points in sorted(curves.get(rep, {}).items()):
            if points:
                xs, ys = zip(*points)
                ax.plot(xs, ys, label=algo, linewidth=1)
        ax.set_title(rep)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("episode reward")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(representations):]:
        ax.axis("off")
    figure.suptitle(title)
    figure.tight_layout()
    save_png(figure, path)


def save_png(figure, path) -> None:
    """A matplotlib figure as PNG bytes without a timestamp or software tag, written atomically to ``path``."""
    import io

    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=80, metadata={"Software": None})
    plt.close(figure)
    atomic_write_bytes(path, buffer.getvalue())


def headline(cell: dict) -> dict[str, float | None]:
    """The few flat figures of one (algorithm, representation) that ``dvc metrics show`` prints: the best
    seed's GT success with its 95 % interval, the mean over seeds, what the reward model said, the paper's."""
    best, paper = cell["best"], cell["paper"] or {}
    return {"gt_success": best["gt_success_rate"], "gt_ci_low": best["gt_success_ci95"][0],
            "gt_ci_high": best["gt_success_ci95"][1], "gt_success_mean": cell["gt_success_rate"]["mean"],
            "predicted_success": best["predicted_success_rate"], "disagreement": best["disagreement_rate"],
            "avg_reward": best["avg_reward"], "avg_task_success_pct": best["avg_task_success_pct"],
            "paper_avg_task_success_pct": paper.get("avg_task_success_pct")}


def success_csv(cells: dict) -> bytes:
    """``success_by_representation.csv``: one row per cell, avg. task success and GT success (%) means."""
    return csv_bytes(["representation", "algorithm", "avg_task_success_pct", "gt_success_pct"],
                     [[c["representation"], c["algorithm"], c["avg_task_success_pct"]["mean"],
                       round(100 * c["gt_success_rate"]["mean"], 4)] for c in cells.values()])


def reward_model_summary(manifest: dict) -> dict:
    """What the report says of the reward model, from its manifest's ``chosen`` entry."""
    chosen = manifest["chosen"]
    return {"config": chosen["config"], "round": chosen.get("round", 1), "mined_frames": chosen.get("mined_frames", 0)}


def results_markdown(params, cells: dict, filmed: dict, reward_model: dict, paper_timesteps: int,
                     scripted: dict | None = None) -> str:
    """``reports/results.md``: the table, what each figure means, the controls, the deviations, the plots."""
    cfg = params.policy
    extra = cfg.extra_seeds
    extra_seeds = f" ({', '.join(extra.representations)}: also {list(extra.seeds)})" if extra.representations else ""
    reduced = [c for c in cells.values() if not c["paper_protocol"]]
    lines = [
        f"# Results: profile `{params.profile}`",
        "",
        "Generated by `dvc repro` (stage `report`); do not edit. Ours: best run over seeds "
        f"{list(cfg.seeds)}{extra_seeds} (the paper reports its best of five), then mean ± std over seeds. "
        f"Lever setting `{cfg.setting}` (`ablation.settings`, `policy.setting`)"
        f"{'' if cfg.setting == 'sb3_defaults' else ', a deviation from the paper: see † below'}. "
        f"Paper: Table 1 of the paper. Test: {params.evaluation.timesteps} timesteps per policy "
        f"(paper: {paper_timesteps}), deterministic actions, episode k seeded {params.evaluation.seed} + k.",
        "",
        "Avg. reward = mean episode sum of the reward model's success probabilities. Avg. task success (%) = 100 x "
        "mean predicted success probability at each episode's last step (our reading of the paper's metric). "
        "GT success rate = fraction of test episodes in which the simulator's ground truth (cube held and lifted) "
        "held, with the best run's 95 % Wilson interval in brackets. GT, all seeds: full / cloning only = GT success "
        "over every seed's test episodes of the trained policies, and of the same models right after their "
        "scripted demonstrations, before any RL step (the same episodes; – where no demonstrations), with the 95 % "
        "Wilson interval: what RL adds over behaviour cloning. Paper protocol = the same algorithm and state "
        f"trained with setting `{cfg.paper_protocol.setting}` (SB3's defaults, no demonstrations: stage "
        "`paper_protocol`, `policy.paper_protocol`) at the same budget, on the same test episodes (– where none was "
        "trained): what the setting's levers add. "
        f"Test episodes per policy: at least {dict(params.evaluation.min_episodes)}.",
        "",
        table_markdown(cells, cfg.algorithms, cfg.representations),
        scripted_text(scripted),
        "",
        *rl_over_cloning_text(cells, cfg.algorithms, cfg.representations, PAPER_LABELS),
    ]
    if reward_model["round"] > 1:
        lines += [f"Reward model: {reward_model['config']}, second round with {reward_model['mined_frames']} mined "
                  "hard frames (stage `mine_examples`; a deviation from the paper, which trains its classifier "
                  "once).", ""]
    if reduced:
        lines += ["† Not the paper's protocol:", ""]
        lines += [f"- {c['algorithm']} x {c['representation']}: {'; '.join(c['deviations'])}" for c in reduced]
        lines.append("")
    lines += ["Embeddings: EfficientNet-Lite0 (ImageNet, 1280-d) unless `representations.embedding.backbone` is "
              "resnet50; the paper used Keras ResNet50 (2048-d), whose weights cannot be downloaded here.", "",
              "Plots: `reports/results/training_curves.png`, `reports/results/test_curves.png`, "
              "`reports/results/success_by_representation.png`. Filmstrips (stage `film_policy`: a policy's first "
              "GT-successful and first failed test episode, each frame captioned with its reward, GT = ground truth "
              "held), of the best policy of each filmed representation: "
              + ", ".join(f"`{info['folder']}/{outcome}.png` ({rep}, seed {info[outcome]})"
                          for rep, info in filmed.items() for outcome in ("success", "failure") if outcome in info)
              + ".",
              "", f"Machine: {platform.machine()}, Python {platform.python_version()}.", ""]
    return "\n".join(lines)
