"""Intervals for success rates and the paired test of two policies on the same episodes: evaluation (each
policy's test episodes) and the reports (episodes pooled over seeds) compute them the same way. A leaf module: it
imports nothing of this package."""

from __future__ import annotations

import math
from collections.abc import Sequence


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a binomial proportion ``successes / n``."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def mcnemar_exact(first_only: int, second_only: int) -> float:
    """The two-sided exact McNemar p-value of two policies played on the very same episodes: ``first_only``
    episodes that only the first succeeded in, ``second_only`` that only the second did (the episodes both or
    neither succeeded in say nothing about a difference). It is the binomial test of ``first_only`` of the
    ``first_only + second_only`` differing episodes at 1/2; 1.0 where none differs."""
    if first_only < 0 or second_only < 0:
        raise ValueError(f"need counts >= 0, got {first_only} and {second_only}")
    differing = first_only + second_only
    if differing == 0:
        return 1.0
    tail = sum(math.comb(differing, k) for k in range(min(first_only, second_only) + 1))
    return min(1.0, 2 * tail / 2 ** differing)


#: The counts of :func:`paired_counts`, which add up over seeds (:func:`pooled_paired`).
PAIRED_COUNTS = ("policy_only", "control_only", "both", "neither")


def paired_counts(policy: Sequence[bool], control: Sequence[bool]) -> dict:
    """Per-episode successes of a policy and of a control on the very same episodes -> in how many only the
    policy succeeded (``policy_only``), only the control (``control_only``), both, neither, and the exact McNemar
    p-value of the difference (``mcnemar_p``)."""
    if len(policy) != len(control):
        raise ValueError(f"paired outcomes need as many control episodes as policy ones: {len(policy)} and "
                         f"{len(control)}")
    counts = dict.fromkeys(PAIRED_COUNTS, 0)
    for first, second in zip(policy, control):
        counts[("neither", "control_only", "policy_only", "both")[2 * bool(first) + bool(second)]] += 1
    return pooled_paired([counts])


def pooled_paired(pairs: Sequence[dict]) -> dict:
    """:func:`paired_counts` added over ``pairs`` (one per seed: independent episodes), with the McNemar p-value
    of the sums."""
    counts = {key: sum(int(p[key]) for p in pairs) for key in PAIRED_COUNTS}
    return {**counts, "mcnemar_p": round(mcnemar_exact(counts["policy_only"], counts["control_only"]), 6)}
