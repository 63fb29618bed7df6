"""The controls beside each cell of Table 1 and of the spread study, and how the reports say them.

A cell's test episodes pooled over its seeds (:func:`pooled`), the same actors right after their demonstrations
on the very same episodes (``bc_only``, with the paired comparison: :func:`pepperlift.core.stats.paired_counts`),
the paper's protocol and the scripted demonstrator (:func:`controls`).
"""

from __future__ import annotations

from pepperlift.core.stats import pooled_paired, wilson_interval


def fmt(value: float) -> str:
    """A figure as the reports print it (0, small values in scientific notation, else three digits)."""
    if value == 0:
        return "0"
    if abs(value) < 0.01:
        return f"{value:.1e}"
    return f"{value:.3f}" if abs(value) < 10 else f"{value:.2f}"


def pooled_text(pooled_figures: dict | None) -> str:
    """A pooled figure (:func:`pooled`) as the tables print it: rate [95 % interval] of episodes; – for none."""
    if pooled_figures is None:
        return "–"
    low, high = pooled_figures["gt_success_ci95"]
    return f"{fmt(pooled_figures['gt_success_rate'])} [{fmt(low)}, {fmt(high)}] of {pooled_figures['episodes']}"


def pooled(summaries: list[dict]) -> dict:
    """GT success over every test episode of ``summaries`` (one per seed), with its 95 % Wilson interval."""
    successes = sum(round(s["gt_success_rate"] * s["episodes"]) for s in summaries)
    episodes = sum(s["episodes"] for s in summaries)
    low, high = wilson_interval(successes, episodes)
    return {"gt_success_rate": round(successes / episodes, 6), "gt_success_ci95": [round(low, 6), round(high, 6)],
            "episodes": episodes, "seeds": len(summaries)}


def pooled_control(summaries: list[dict]) -> dict:
    """:func:`pooled` for a control played on the policies' own test episodes, with the paired comparison
    (``paired``: :func:`~pepperlift.core.stats.pooled_paired`, policy against control) where every seed has it."""
    out = pooled(summaries)
    if all("paired" in s for s in summaries):
        out["paired"] = pooled_paired([s["paired"] for s in summaries])
    return out


def paired_text(paired: dict | None, control: str = "the clone") -> str:
    """What a policy did beside a control on the same episodes (:func:`~pepperlift.core.stats.paired_counts`), in
    words: how many it lifted that the control did not and the reverse, McNemar's p, and the verdict at 5 %."""
    if not paired:
        return "no paired record"
    wins, losses, p = paired["policy_only"], paired["control_only"], paired["mcnemar_p"]
    verdict = ("no difference shown" if p >= 0.05 else "RL better" if wins > losses else f"RL worse than {control}")
    return f"+{wins} / −{losses} episodes against {control}, McNemar p = {p:.3g}: {verdict}"


def rl_over_cloning_text(cells: dict, algorithms, representations, labels: dict[str, str]) -> list[str]:
    """The lines of reports/results.md on what RL adds over behaviour cloning, one per cell with demonstrations:
    GT success pooled over the seeds after RL and right after the demonstrations, on the same test episodes, and
    the paired difference (:func:`paired_text`); ``labels``: each representation's name in the report."""
    lines = []
    for rep in representations:
        for algo in algorithms:
            figures = cells[f"{algo}-{rep}"]["controls"]
            if "bc_only" in figures:
                lines.append(f"- {algo.upper()} × {labels.get(rep, rep)}: after RL {pooled_text(figures['full'])}"
                             f", cloning only {pooled_text(figures['bc_only'])}; "
                             f"{paired_text(figures['bc_only'].get('paired'))}.")
    if not lines:
        return []
    return ["What RL adds over behaviour cloning, on the same test episodes (every seed's, pooled): GT success after "
            "RL and of the same actor right after its demonstrations; +n / −m = the episodes only the trained actor "
            "lifted / only its clone lifted; McNemar's exact test on those.", "", *lines, ""]


SCRIPTED = {"scripted": "clean", "scripted_noisy": "noisy"}


def controls(runs: list[dict], scripted: dict | None = None, paper_protocol: list[dict] | None = None) -> dict:
    """What the cell's policies lift (``full``) beside the same models right after their demonstrations, before
    any RL step (``bc_only``, where every seed was trained from demonstrations), each pooled over the seeds' test
    episodes (the very same episodes for both); policies of the same algorithm and representation trained with the
    paper's protocol (``paper_protocol``: stage paper_protocol's records of this cell, pooled, where there are
    some); and the scripted demonstrator on the first test episodes, clean (``scripted``) and with the
    demonstrations' noise (``scripted_noisy``), where ``scripted`` (``metrics/scripted.json``) has them."""
    out = {"full": pooled(runs)}
    if all("bc_only" in run for run in runs):
        out["bc_only"] = pooled_control([run["bc_only"] for run in runs])
    if paper_protocol:
        out["paper_protocol"] = {**pooled(paper_protocol), "setting": paper_protocol[0]["setting"],
                                 "train_timesteps": sorted({r["train_timesteps"] for r in paper_protocol})}
    for key, variant in SCRIPTED.items():
        figures = (scripted or {}).get(variant)
        if figures:
            out[key] = {k: figures[k] for k in ("gt_success_rate", "gt_success_ci95", "episodes")}
    return out


def scripted_text(scripted: dict | None) -> str:
    """One sentence on the scripted demonstrator's control (``metrics/scripted.json``)."""
    if not scripted or not scripted.get("clean"):
        reason = (scripted or {}).get("reason", "no record")
        return f"Scripted demonstrator: none for this profile ({reason})."
    clean, noisy = scripted["clean"], scripted["noisy"]
    return (f"Scripted demonstrator (the setting's grasp and retries, reading no observation) on the first "
            f"{clean['episodes']} test episodes: GT {pooled_text(clean)} clean, {pooled_text(noisy)} with the "
            f"demonstrations' noise sigma {scripted['sigma']:g}: a state that does no better than it adds nothing "
            "to the script.")
