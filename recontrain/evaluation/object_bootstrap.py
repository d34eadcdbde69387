"""How far a run's test objects pin down the classifiers' ROC-AUC: the test objects resampled with
replacement (each with all its attempts), the ROC-AUC of every classifier and its difference from a reference
classifier's taken on each draw, and their 2.5 and 97.5 percentiles.

Attempts on one object share its shape and its success rate, so they are not independent samples; with 13-15
test objects a resampling of attempts would claim far more certainty than the objects give. All classifiers
are scored on the same draw, so a difference keeps the pairing (docs/reference.md#statistics).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

DRAWS = 2000


def rank_roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """ROC-AUC as the Mann-Whitney statistic: the mean rank of the successes among all attempts (ties
    averaged), less its least value, over the number of success-failure pairs; NaN with one class only.
    `classifiers.roc_auc` gives the same by scikit-learn at 18x the time a call (1.6 against 0.09 ms on 774
    attempts), and a report takes 10,000."""
    y = np.asarray(labels).astype(bool)
    positives, negatives = int(y.sum()), int((~y).sum())
    if positives == 0 or negatives == 0:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[y].sum() - positives * (positives + 1) / 2) / (positives * negatives))


def object_bootstrap(
    labels: np.ndarray,
    scores: dict[str, np.ndarray],
    objects: np.ndarray,
    reference: str,
    draws: int = DRAWS,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """Per classifier: `roc_auc_low` and `roc_auc_high`, the 95% interval of its ROC-AUC over object
    resamplings; for all but `reference`, `vs_reference_low` and `vs_reference_high` of its ROC-AUC less the
    reference's, `vs_reference` that difference on all the attempts, and `above_reference`, the share of
    draws where it was higher. `scores` hold each classifier's scores of the same attempts `labels` [A], whose
    objects are `objects` [A]."""
    labels, objects = np.asarray(labels).astype(bool), np.asarray(objects)
    scores = {name: np.asarray(s) for name, s in scores.items()}
    members = [np.flatnonzero(objects == o) for o in np.unique(objects)]
    rng = np.random.default_rng(seed)
    aucs: dict[str, list[float]] = {name: [] for name in scores}
    for _ in range(draws):
        rows = np.concatenate([members[i] for i in rng.integers(0, len(members), len(members))])
        for name, s in scores.items():
            aucs[name].append(rank_roc_auc(labels[rows], s[rows]))
    drawn = {name: np.array(a) for name, a in aucs.items()}
    ref = drawn[reference]
    out: dict[str, dict[str, float]] = {}
    for name, a in drawn.items():
        ok = ~np.isnan(a)  # a draw of objects with one outcome only has no ROC-AUC
        low, high = np.percentile(a[ok], [2.5, 97.5]) if ok.any() else (np.nan, np.nan)
        out[name] = {"roc_auc_low": float(low), "roc_auc_high": float(high)}
        if name != reference:
            ok &= ~np.isnan(ref)
            d = a[ok] - ref[ok]
            d_low, d_high = np.percentile(d, [2.5, 97.5]) if len(d) else (np.nan, np.nan)
            lead = rank_roc_auc(labels, scores[name]) - rank_roc_auc(labels, scores[reference])
            out[name] |= {"vs_reference": lead, "vs_reference_low": float(d_low),
                          "vs_reference_high": float(d_high),
                          "above_reference": float(np.mean(d > 0)) if len(d) else float("nan")}  # fmt: skip
    return out
