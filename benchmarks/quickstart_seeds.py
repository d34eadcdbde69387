"""The README's quality figures: the quickstart run end to end under several seeds, each figure reported as
the mean and range over them, with the CPU named.

    .venv/bin/python benchmarks/quickstart_seeds.py [--seeds 0 1 2] [--root runs/seeds] [--out FILE.md]

Each seed is a whole `recon-grasp run quickstart --set run.seed=S` (data, training, evaluation and trials),
in its own run directory; a finished seed is only read again, so the script resumes where it stopped. Then
the markdown table the README shows, and the planners compared on all the seeds' trial scenes pooled (each
success rate's 95% interval, each two planners' paired difference and McNemar p-value); `--out` also writes
them (and the numbers as JSON beside). The minutes of each part of a run come from its logs/timings.jsonl.
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipelines.engine.timings import time_spent
from recontrain.planning.trial_report import METHOD_LABELS, paired_table, summarise_trials, trial_columns

RECON = {"iou": "IoU", "chamfer_l1": "Chamfer-L1", "normal_consistency": "normal consistency"}


def cpu_name() -> str:
    """The processor's model name and the cores torch may use."""
    try:
        names = [ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                 if ln.startswith("model name")]  # fmt: skip
    except OSError:
        names = []
    name = names[0] if names else platform.processor() or platform.machine()
    return f"{name}, {torch.get_num_threads()} cores"


def run_seed(root: Path, seed: int) -> tuple[dict[str, Any], float]:
    """The seed's report numbers and the wall-clock seconds of its run (0 if it was finished before)."""
    run = root / f"seed-{seed}"
    done = run / "report" / "metrics.json"
    seconds = 0.0
    if not (run / "seconds.json").is_file():
        start = time.perf_counter()
        cmd = [sys.executable, "-c", "from cli import app; app()", "run", "quickstart", "--run", str(run),
               "--set", f"run.seed={seed}"]  # fmt: skip
        subprocess.run(cmd, check=True, cwd=Path(__file__).resolve().parents[1])
        seconds = time.perf_counter() - start
        (run / "seconds.json").write_text(json.dumps({"seconds": seconds}))
    seconds = json.loads((run / "seconds.json").read_text())["seconds"]
    return json.loads(done.read_text()), seconds


def figures(metrics: dict[str, Any]) -> dict[str, float]:
    """The quality figures of one run, by name."""
    out: dict[str, float] = {}
    for model, groups in (metrics.get("reconstruction") or {}).items():
        for group, by_metric in groups.items():
            for key, label in RECON.items():
                out[f"{model} {label} ({group})"] = by_metric[key]["mean"]
    for model, g in (metrics.get("grasps") or {}).items():
        out[f"{model} F1 at 0.5"] = g["f1"]
        out[f"{model} ROC-AUC"] = g["roc_auc"]
        if "roc_auc_within" in g:
            out[f"{model} ROC-AUC within an object"] = g["roc_auc_within"]
        if "f1_at_threshold" in g:
            out[f"{model} F1 at its validation threshold"] = g["f1_at_threshold"]
        for group, c in (g.get("groups") or {}).items():
            out[f"{model} ROC-AUC ({group})"] = c["roc_auc"]
            if "roc_auc_within" in c:
                out[f"{model} ROC-AUC within an object ({group})"] = c["roc_auc_within"]
    for method, t in (metrics.get("trials") or {}).items():
        out[f"{method} trial success"] = t["all"]["success_rate"]
        if method != "heuristic":  # the heuristic planner has no acceptance rule
            out[f"{method} plans accepted"] = t["all"]["accepted_rate"]
        out[f"{method} median s a plan"] = t["all"]["planning_seconds_median"]
        out[f"{method} plans penetrating the true object"] = t["all"]["penetration_rate"]
    return out


def part_minutes(run: Path) -> dict[str, float]:
    """Minutes of each part of the run (a stage, a model's training, the evaluation, the trials), from
    its logs/timings.jsonl."""
    return {f"minutes of {part}": seconds / 60 for part, seconds in time_spent(run).items()}


def table(per_seed: list[dict[str, float]], seeds: list[int], seconds: list[float]) -> str:
    names = list(dict.fromkeys(k for f in per_seed for k in f))
    lines = [f"| figure | mean | range over seeds {', '.join(map(str, seeds))} |", "|---|---|---|"]
    for name in names:
        values = np.array([f[name] for f in per_seed if f.get(name) is not None], dtype=float)
        if len(values):
            lines.append(f"| {name} | {values.mean():.3f} | {values.min():.3f}-{values.max():.3f} |")
    minutes = np.array(seconds) / 60
    lines.append(f"| wall-clock minutes of `recon-grasp run` | {minutes.mean():.1f} | "
                 f"{minutes.min():.1f}-{minutes.max():.1f} |")  # fmt: skip
    return "\n".join(lines)


def pooled_trials(root: Path, seeds: list[int]) -> str:
    """The seeds' trials as one set of scenes (each seed's objects its own), every planner's success with its
    95% interval, then the planners paired on those scenes."""
    parts = []
    for seed in seeds:
        c = trial_columns(root / f"seed-{seed}" / "trials")
        c["mesh_id"] = np.array([f"seed-{seed}/{m}" for m in c["mesh_id"]])  # the same object, another scene
        parts.append(c)
    pooled = {k: np.concatenate([c[k] for c in parts]) for k in parts[0]}
    if not len(pooled["success"]):
        return ""
    summary = summarise_trials(pooled)
    lines = ["| planner | trials | success (95% interval) |", "|---|---|---|"]
    for method, s in summary.items():
        r = s["all"]
        lines.append(f"| {METHOD_LABELS.get(method, method)} | {r['trials']} | {r['success_rate']:.1%} "
                     f"({r['success_low']:.1%}-{r['success_high']:.1%}) |")  # fmt: skip
    return "\n".join(lines) + "\n\n" + paired_table(summary)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--root", type=Path, default=Path("runs/seeds"))
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (and .json beside)")
    args = parser.parse_args()
    results = [run_seed(args.root, s) for s in args.seeds]
    per_seed = [figures(m) | part_minutes(args.root / f"seed-{s}")
                for (m, _), s in zip(results, args.seeds, strict=True)]  # fmt: skip
    text = f"Quickstart over seeds {', '.join(map(str, args.seeds))} on {cpu_name()}:\n\n"
    text += table(per_seed, args.seeds, [s for _, s in results])
    if trials := pooled_trials(args.root, args.seeds):
        text += f"\n\nThe trials of seeds {', '.join(map(str, args.seeds))} pooled:\n\n{trials}"
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
        args.out.with_suffix(".json").write_text(
            json.dumps({"cpu": cpu_name(), "seeds": args.seeds, "figures": per_seed}, indent=1)
        )


if __name__ == "__main__":
    main()
