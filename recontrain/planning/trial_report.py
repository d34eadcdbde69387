"""The grasp trials' part of the report (cf. the paper's Fig. 7): success per method, per camera placement and
per object, with planning times, penetration of the true object and path collision rates."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from recongen.store.shards import StageReader
from recontrain.evaluation.figures import save_figure

COLUMNS = ("mesh_id", "method", "placement", "success", "accepted", "probability", "planning_seconds",
           "penetrates", "penetration_depth", "path_collides")  # fmt: skip
METHOD_LABELS = {"reconstruction": "Reconstruction-Grasping", "partial-view": "Partial-View-Grasping",
                 "heuristic": "heuristic planner (the data collection's)"}  # fmt: skip


def trial_columns(stage_dir: Path) -> dict[str, np.ndarray]:
    """The columns the summary needs, over every done trials shard."""
    return StageReader(stage_dir).columns(list(COLUMNS))


def _rates(c: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, Any]:
    n = int(keep.sum())
    if n == 0:
        return {"trials": 0}
    t = c["planning_seconds"][keep].astype(float)
    return {
        "trials": n,
        "successes": int(c["success"][keep].sum()),
        "success_rate": float(c["success"][keep].mean()),
        "accepted_rate": float(c["accepted"][keep].mean()),
        "mean_probability": float(np.mean(c["probability"][keep])),
        "planning_seconds_mean": float(t.mean()),
        "planning_seconds_median": float(np.median(t)),
        "penetration_rate": float(c["penetrates"][keep].mean()),
        "penetration_depth_mean_mm": float(c["penetration_depth"][keep].mean() * 1000),
        "path_collision_rate": float(c["path_collides"][keep].mean()),
    }


def summarise_trials(c: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per method: overall, per placement and per object rates (plain JSON types)."""
    out: dict[str, Any] = {}
    objects, placements = dict.fromkeys(c["mesh_id"].tolist()), dict.fromkeys(c["placement"].tolist())
    for method in dict.fromkeys(c["method"].tolist()):
        m = c["method"] == method
        out[method] = {
            "all": _rates(c, m),
            "placements": {p: _rates(c, m & (c["placement"] == p)) for p in placements},
            "objects": {o: _rates(c, m & (c["mesh_id"] == o)) for o in objects},
            "object_placements": {
                o: {p: _rates(c, m & (c["mesh_id"] == o) & (c["placement"] == p)) for p in placements}
                for o in objects
            },
        }
    return out


def trials_table(summary: dict[str, Any]) -> str:
    """Markdown: a row per method and camera placement, then all placements together."""
    lines = ["| planner | camera | trials | success | accepted plans | mean h | planning s, mean (median) | "
             "penetrates true object | mean depth (mm) | joint path collides |",
             "|---" * 10 + "|"]  # fmt: skip
    for method, s in summary.items():
        for where, r in [*s["placements"].items(), ("all", s["all"])]:
            if not r["trials"]:
                continue
            h = r["mean_probability"]  # NaN (null in metrics.json) for the heuristic, which scores nothing
            scored = h is not None and np.isfinite(h)
            accepted, h = (f"{r['accepted_rate']:.0%}", f"{h:.2f}") if scored else ("-", "-")
            lines.append(
                f"| {METHOD_LABELS.get(method, method)} | {where} | {r['trials']} | "
                f"{r['success_rate']:.0%} ({r['successes']}) | {accepted} | "
                f"{h} | {r['planning_seconds_mean']:.1f} "
                f"({r['planning_seconds_median']:.1f}) | {r['penetration_rate']:.0%} | "
                f"{r['penetration_depth_mean_mm']:.1f} | {r['path_collision_rate']:.0%} |"
            )
    return "\n".join(lines)


def objects_table(summary: dict[str, Any]) -> str:
    """Markdown: successes / trials per object, one column per method."""
    methods = list(summary)
    objects = list(dict.fromkeys(o for m in methods for o in summary[m]["objects"]))
    head = " | ".join(METHOD_LABELS.get(m, m) for m in methods)
    lines = [f"| object | {head} |", "|---" * (len(methods) + 1) + "|"]
    for o in objects:
        cells = []
        for m in methods:
            r = summary[m]["objects"].get(o, {"trials": 0})
            cells.append(f"{r.get('successes', 0)}/{r['trials']}")
        lines.append(f"| {o} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def trials_figure(summary: dict[str, Any], path: Path) -> None:
    """Success rate per object, a panel per camera placement, a bar per method (like Fig. 7)."""
    methods = list(summary)
    placements = list(dict.fromkeys(p for m in methods for p in summary[m]["placements"]))
    objects = list(dict.fromkeys(o for m in methods for o in summary[m]["objects"]))
    fig, axes = plt.subplots(1, len(placements), figsize=(2 + 0.9 * len(objects) * len(placements), 3.6),
                             squeeze=False, sharey=True)  # fmt: skip
    width = 0.8 / max(len(methods), 1)
    for ax, placement in zip(axes[0], placements, strict=True):
        for i, m in enumerate(methods):
            rates = [_object_rate(summary[m], o, placement) for o in objects]
            ax.bar(np.arange(len(objects)) + (i - (len(methods) - 1) / 2) * width, rates, width,
                   label=METHOD_LABELS.get(m, m))  # fmt: skip
        ax.set_xticks(range(len(objects)), [o.rsplit("/", 1)[-1] for o in objects], rotation=45, ha="right")
        ax.set_title(f"camera {placement}")
        ax.set_ylim(0, 1)
    axes[0][0].set_ylabel("success rate")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle("Simulated grasp trials on held-out objects (cf. Fig. 7)")
    save_figure(fig, path, 110)


def _object_rate(s: dict[str, Any], mesh_id: str, placement: str) -> float:
    """An object's success rate under one placement, from the per-object-and-placement counts."""
    r = s["object_placements"].get(mesh_id, {}).get(placement, {"trials": 0})
    return r["success_rate"] if r["trials"] else 0.0
