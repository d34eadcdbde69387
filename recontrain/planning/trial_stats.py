"""How far trial counts tell planners apart: a Wilson interval on a success rate, and two planners compared on
the scenes both tried (the exact McNemar test on the scenes where one succeeded and the other did not).

The planners run on the same scenes (object, resting orientation, camera), so their outcomes are paired: the
scenes both win or both lose say nothing about which is better, and the test counts only the discordant ones
(docs/reference.md#statistics).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Z95 = 1.959963984540054
"""The standard normal's 97.5% quantile: two-sided 95% intervals."""


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate: unlike the normal one it stays inside [0, 1] and keeps its
    coverage at the few dozen trials a run makes. (0, 1) for no trials."""
    if trials == 0:
        return 0.0, 1.0
    p, z2 = successes / trials, z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: under 'neither planner is better' each discordant scene is a fair
    coin, so the smaller count is Binomial(only_a + only_b, 1/2); twice its lower tail, at most 1."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def scene_keys(c: dict[str, np.ndarray]) -> np.ndarray:
    """One key per trial row naming its scene: the object, its resting orientation and the camera."""
    rows = zip(c["mesh_id"], c["orientation"], c["placement"], strict=True)
    return np.array([f"{m}|{o}|{p}" for m, o, p in rows])


def paired_comparison(c: dict[str, np.ndarray], a: str, b: str) -> dict[str, Any]:
    """Methods `a` and `b` on the scenes both tried: how many each won alone, the paired difference of their
    success rates (a - b) with its 95% interval (normal approximation on the paired outcomes), and the exact
    McNemar p-value."""
    keys = scene_keys(c)
    won = {m: dict(zip(keys[c["method"] == m], c["success"][c["method"] == m].astype(bool), strict=True))
           for m in (a, b)}  # fmt: skip
    shared = [k for k in won[a] if k in won[b]]
    pairs = np.array([(won[a][k], won[b][k]) for k in shared], bool).reshape(-1, 2)
    n = len(pairs)
    only_a, only_b = int((pairs[:, 0] & ~pairs[:, 1]).sum()), int((~pairs[:, 0] & pairs[:, 1]).sum())
    out: dict[str, Any] = {"scenes": n, "both": int(pairs.all(1).sum()), "only_a": only_a, "only_b": only_b,
                           "p_value": mcnemar_exact_p(only_a, only_b)}  # fmt: skip
    if n:
        d = pairs[:, 0].astype(float) - pairs[:, 1].astype(float)  # +1, 0 or -1 a scene
        out["difference"] = float(d.mean())
        if n > 1:  # one scene has no spread to take an interval from
            half = Z95 * d.std(ddof=1) / math.sqrt(n)
            out |= {"difference_low": float(d.mean() - half), "difference_high": float(d.mean() + half)}
    return out
