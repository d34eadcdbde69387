"""The grasp trials' part of the report (cf. the paper's Fig. 7): success per method, per camera placement and
per object, with planning times, penetration of the true object and path collision rates; each success rate's
95% interval and each two planners compared on the scenes both tried (`trial_stats`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from recongen.store.shards import StageReader
from recontrain.evaluation.figures import save_figure
from recontrain.planning.trial_stats import paired_comparison, wilson_interval

COLUMNS = ("mesh_id", "method", "placement", "orientation", "success", "accepted", "probability",
           "planning_seconds", "penetrates", "penetration_depth", "path_collides")  # fmt: skip
METHOD_LABELS = {"reconstruction": "Reconstruction-Grasping", "partial-view": "Partial-View-Grasping",
                 "heuristic": "heuristic planner (the data collection's)"}  # fmt: skip


def trial_columns(stage_dir: Path) -> dict[str, np.ndarray]:
    """The columns the summary needs, over every done trials shard; `rehearsal` is 'off' in shards made
    before rehearsals were recorded."""
    return StageReader(stage_dir).columns([*COLUMNS, "rehearsal"], missing={"rehearsal": "off"})


def _rates(c: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, Any]:
    n = int(keep.sum())
    if n == 0:
        return {"trials": 0}
    t = c["planning_seconds"][keep].astype(float)
    successes = int(c["success"][keep].sum())
    low, high = wilson_interval(successes, n)
    return {
        "trials": n,
        "successes": successes,
        "success_rate": successes / n,
        "success_low": low,
        "success_high": high,
        "accepted_rate": float(c["accepted"][keep].mean()),
        "mean_probability": float(np.mean(c["probability"][keep])),
        "planning_seconds_mean": float(t.mean()),
        "planning_seconds_median": float(np.median(t)),
        "penetration_rate": float(c["penetrates"][keep].mean()),
        "penetration_depth_mean_mm": float(c["penetration_depth"][keep].mean() * 1000),
        "path_collision_rate": float(c["path_collides"][keep].mean()),
        **_rehearsals(c, keep),
    }


def _rehearsals(c: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, Any]:
    """The share of plans rehearsed on the reconstruction and, of those, the share that lifted it; and the
    trial success of the plans that did and did not (nothing where none was rehearsed)."""
    said = c.get("rehearsal")
    # 'off', or 'off: ' and why the reconstruction could not be staged: no rehearsal ran
    if said is None or not (ran := keep & ~np.char.startswith(said.astype(str), "off")).any():
        return {}
    lifted, dropped = ran & (said == ""), ran & (said != "")
    return {
        "rehearsed_rate": float(ran.sum() / keep.sum()),
        "rehearsal_lifted_rate": float(lifted.sum() / ran.sum()),
        "success_if_lifted": float(c["success"][lifted].mean()) if lifted.any() else None,
        "success_if_dropped": float(c["success"][dropped].mean()) if dropped.any() else None,
    }


def summarise_trials(c: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per method: overall, per placement and per object rates, and the comparison with each method after it
    on the scenes both tried (plain JSON types)."""
    out: dict[str, Any] = {}
    objects, placements = dict.fromkeys(c["mesh_id"].tolist()), dict.fromkeys(c["placement"].tolist())
    methods = list(dict.fromkeys(c["method"].tolist()))
    for i, method in enumerate(methods):
        m = c["method"] == method
        out[method] = {
            "all": _rates(c, m),
            "placements": {p: _rates(c, m & (c["placement"] == p)) for p in placements},
            "objects": {o: _rates(c, m & (c["mesh_id"] == o)) for o in objects},
            "object_placements": {
                o: {p: _rates(c, m & (c["mesh_id"] == o) & (c["placement"] == p)) for p in placements}
                for o in objects
            },
            "paired": {other: paired_comparison(c, method, other) for other in methods[i + 1 :]},
        }
    return out


def trials_table(summary: dict[str, Any]) -> str:
    """Markdown: a row per method and camera placement, then all placements together."""
    lines = ["| planner | camera | trials | success (successes; 95% interval) | accepted plans | lifted in "
             "rehearsal | mean h | planning s, mean (median) | penetrates true object | mean depth (mm) | "
             "joint path collides |", "|---" * 11 + "|"]  # fmt: skip
    for method, s in summary.items():
        for where, r in [*s["placements"].items(), ("all", s["all"])]:
            if not r["trials"]:
                continue
            h = r["mean_probability"]  # NaN (null in metrics.json) for the heuristic, which scores nothing
            scored = h is not None and np.isfinite(h)
            accepted, h = (f"{r['accepted_rate']:.0%}", f"{h:.2f}") if scored else ("-", "-")
            lifted = f"{r['rehearsal_lifted_rate']:.0%}" if "rehearsal_lifted_rate" in r else "-"
            lines.append(
                f"| {METHOD_LABELS.get(method, method)} | {where} | {r['trials']} | "
                f"{r['success_rate']:.0%} ({r['successes']}{_interval(r)}) | {accepted} | {lifted} | "
                f"{h} | {r['planning_seconds_mean']:.1f} "
                f"({r['planning_seconds_median']:.1f}) | {r['penetration_rate']:.0%} | "
                f"{r['penetration_depth_mean_mm']:.1f} | {r['path_collision_rate']:.0%} |"
            )
    return "\n".join(lines)


def _interval(r: dict[str, Any]) -> str:
    """'; 44-71%' to follow the successes, or '' for rates from before the intervals were kept."""
    if "success_low" not in r:
        return ""
    return f"; {r['success_low']:.0%}-{r['success_high']:.0%}".replace("%-", "-")


def paired_table(summary: dict[str, Any]) -> str:
    """Markdown: each two planners on the scenes both tried, the scenes each won alone, the paired difference
    with its 95% interval and the exact McNemar p-value; '' where there is one planner."""
    lines = ["| planners (A against B) | scenes | both succeeded | A alone | B alone | "
             "A - B (95% interval) | McNemar p |", "|---" * 7 + "|"]  # fmt: skip
    for a, s in summary.items():
        for b, p in (s.get("paired") or {}).items():
            if not p["scenes"]:
                continue
            names = f"{METHOD_LABELS.get(a, a)} against {METHOD_LABELS.get(b, b)}"
            diff = f"{p['difference']:+.0%}"
            if "difference_low" in p:
                diff += f" ({p['difference_low']:+.0%} to {p['difference_high']:+.0%})"
            counts = f"{p['scenes']} | {p['both']} | {p['only_a']} | {p['only_b']}"
            lines.append(f"| {names} | {counts} | {diff} | {_p_value(p['p_value'])} |")
    return "\n".join(lines) if len(lines) > 2 else ""


def _p_value(p: float) -> str:
    return f"{p:.2f}" if p >= 0.01 else "< 0.01"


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
