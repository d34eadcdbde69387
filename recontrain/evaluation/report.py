"""The run's report: `report.md` with the Table I and Fig. 4 analogues beside the paper's numbers,
`metrics.json`, a per-view CSV, and PNG figures (F1 bars, calibration, a gallery of cloud / PointSDF /
VoxelCNN / truth, and SDF slices). Every number in it comes from the evaluation results passed in."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: no display on a server

from recongen.store.records import write_bytes_atomic
from recontrain.evaluation.classifiers import all_positive_f1, success_rate
from recontrain.evaluation.held_out import METRICS
from recontrain.planning.trial_report import objects_table, paired_table, trials_table


def _paper(iou: tuple[float, float], chamfer: tuple[float, float], normals: tuple[float, float]) -> dict:  # type: ignore[type-arg]
    return {"iou": iou, "chamfer_l1": chamfer, "normal_consistency": normals}


PAPER_TABLE_I = {
    "pointsdf": {
        "Grasp DB": _paper((0.71933, 0.18807), (0.00150, 0.00432), (0.83611, 0.06540)),
        "YCB": _paper((0.56975, 0.28807), (0.00256, 0.00237), (0.77919, 0.10078)),
    },
    "voxelcnn": {
        "Grasp DB": _paper((0.53172, 0.20040), (0.00296, 0.00116), (0.83625, 0.06094)),
        "YCB": _paper((0.44039, 0.23304), (0.00458, 0.00230), (0.78665, 0.07273)),
    },
}
"""Mean (std) of Table I of the paper (Van der Merwe et al., ICRA 2020)."""

LABELS = {"pointsdf": "PointSDF", "voxelcnn": "VoxelCNN", "iou": "IoU", "chamfer_l1": "Chamfer-L1",
          "normal_consistency": "Normal consistency"}  # fmt: skip


def _cell(stats: dict[str, float]) -> str:
    return f"{stats['mean']:.5f} ({stats['std']:.5f})"


def table_i(summary: dict[str, Any]) -> str:
    """Markdown: one column per (model, group) of this run, then the paper's columns."""
    cols = [(m, g) for m in ("pointsdf", "voxelcnn") if m in summary for g in summary[m]]
    paper = [(m, g) for m in PAPER_TABLE_I for g in PAPER_TABLE_I[m]]
    head = [f"{LABELS[m]}, {g} (n={summary[m][g]['iou']['objects']})" for m, g in cols]
    head += [f"paper: {LABELS[m]}, {g}" for m, g in paper]
    lines = ["| metric | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for metric in METRICS:
        row = [_cell(summary[m][g][metric]) for m, g in cols]
        row += ["{:.5f} ({:.5f})".format(*PAPER_TABLE_I[m][g][metric]) for m, g in paper]
        lines.append(f"| {LABELS[metric]} | " + " | ".join(row) + " |")
    return "\n".join(lines)


GRASP_LABELS = {"grasp-blind": "geometry-blind baseline (config + extent)"}


def grasp_table(grasps: dict[str, dict[str, Any]]) -> str:
    """One row per classifier, from its calibrated probabilities, then the reference of calling every attempt
    a success: what F1 at 0.5 is to be read against."""
    lines = ["| classifier | F1 at 0.5 | precision | recall | F1 at its val threshold (t) | ROC-AUC (95%) | "
             "less the blind baseline's (95%; draws above) | ROC-AUC within an object (objects) | ECE | "
             "Brier | test attempts (successes) |", "|---" * 11 + "|"]  # fmt: skip
    for name, s in grasps.items():
        auc, versus = _auc(s["roc_auc"]), ""
        if s.get("roc_auc_low") is not None:
            auc += f" ({s['roc_auc_low']:.2f}-{s['roc_auc_high']:.2f})"
        if s.get("vs_reference") is not None and s.get("vs_reference_low") is not None:
            versus = (f"{s['vs_reference']:+.3f} ({s['vs_reference_low']:+.2f} to "
                      f"{s['vs_reference_high']:+.2f}; {s['above_reference']:.0%})")  # fmt: skip
        within = f"{_auc(s['roc_auc_within'])} ({s['objects_within']})" if "roc_auc_within" in s else "n/a"
        tuned = f"{s['f1_at_threshold']:.3f} ({s['threshold']:.2f})" if "threshold" in s else "n/a"
        ece, brier = (f"{s[k]:.3f}" if k in s else "n/a" for k in ("ece", "brier"))
        lines.append(f"| {GRASP_LABELS.get(name, name)} | {s['f1']:.3f} | {s['precision']:.3f} | "
                     f"{s['recall']:.3f} | {tuned} | {auc} | {versus} | {within} | {ece} | {brier} | "
                     f"{s['samples']} ({s['positives']}) |")  # fmt: skip
    if grasps:
        s = next(iter(grasps.values()))
        rate = success_rate(s)
        lines.append(f"| reference: every attempt called a success | {all_positive_f1(s):.3f} | {rate:.3f} | "
                     f"1.000 | | 0.500 | | 0.500 | | | {s['samples']} ({s['positives']}) |")  # fmt: skip
    return "\n".join(lines)


def _auc(value: float | None) -> str:
    """An AUC cell: NaN fresh, null once read back from metrics.json (one class only) -> 'n/a'."""
    return "n/a" if value is None or math.isnan(value) else f"{value:.3f}"


def grasp_group_table(grasps: dict[str, dict[str, Any]]) -> str:
    """ROC-AUC, ROC-AUC within an object and F1 at 0.5 of each classifier on each collection's test attempts
    alone ('' when the scores have no collections, as a report from before them)."""
    groups = list(dict.fromkeys(g for s in grasps.values() for g in s.get("groups", {})))
    if not groups:
        return ""
    head = " | ".join(f"{g}: ROC-AUC, within an object, F1 at 0.5" for g in groups)
    lines = [f"| classifier | {head} |", "|---|" + "---|" * len(groups)]
    for name, s in grasps.items():
        cells = []
        for g in groups:
            if (c := s.get("groups", {}).get(g)) is None:
                cells.append("")
                continue
            within = _auc(c["roc_auc_within"]) if "roc_auc_within" in c else "n/a"
            cells.append(f"{_auc(c['roc_auc'])}, {within}, {c['f1']:.3f} ({c['samples']} attempts)")
        lines.append(f"| {GRASP_LABELS.get(name, name)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_rows(rows: list[dict[str, Any]], path: Path) -> None:
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    write_bytes_atomic(path, text.getvalue().encode())


def _finite(obj: Any) -> Any:
    """NaN (an AUC with one class in the test set) as null, so metrics.json is strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_report(
    out: Path,
    run_info: dict[str, Any],
    summary: dict[str, Any] | None,
    grasps: dict[str, dict[str, Any]] | None,
    figures: list[tuple[str, str]],
    trials: dict[str, Any] | None = None,
) -> Path:
    """report.md and metrics.json in `out`; `figures` are (file, caption) already written there."""
    recon = (
        f"{run_info['test_objects']} test objects, {run_info['test_views']} test views evaluated, "
        f"meshes by MISE to {run_info['resolution']}^3"
        if summary
        else "reconstruction not evaluated"
    )
    lines = [f"# recon-grasp report: run `{run_info['name']}`", "",
             f"Pipeline hash `{run_info['pipeline_hash']}`, seed {run_info['seed']}; {recon}. "
             "Every number below was computed by this run.", ""]  # fmt: skip
    if summary:
        lines += ["## Reconstruction of held-out objects (cf. Table I)", "",
                  "Mean (std) over test objects (each object's views averaged first), meshes normalised to a "
                  "longest side of 1 by the true mesh's box. The paper's columns are its Grasp Database and "
                  "YCB test sets; this run's columns are its own test objects, grouped by collection.", "",
                  table_i(summary), "", "Per view: `reconstruction.csv`.", ""]  # fmt: skip
    if grasps:
        lines += ["## Grasp success classifiers (cf. Fig. 4)", "",
                  "From the calibrated probabilities. ROC-AUC within an object: each test object's attempts "
                  "ranked alone, averaged over the objects with both outcomes; what a planner choosing among "
                  "the grasps of one cloud relies on. The 95% intervals resample the test objects, each with "
                  "all its attempts, and score every classifier on the same draws "
                  "(docs/reference.md#statistics).", "", grasp_table(grasps), ""]  # fmt: skip
        if by_group := grasp_group_table(grasps):
            lines += ["By the collection of the test object:", "", by_group, ""]
    if trials:
        lines += ["## Simulated grasp trials on held-out objects (cf. Fig. 7)", "",
                  "Each object rests on the table in a few orientations, each seen by the high and the low "
                  "camera; each planner plans the whole arm-hand configuration for that cloud, which is set "
                  "in pybullet (no motion planner), closed and lifted 15 cm. Penetration: a robot point "
                  "deeper than 3 mm inside the true mesh; path: the straight joint-space line from the "
                  "parked arm. Lifted in rehearsal: of the plans tried first on the reconstructed object "
                  "in pybullet (`trial.rehearse`), the share that lifted it.", "",
                  trials_table(trials), ""]  # fmt: skip
        if paired := paired_table(trials):
            lines += ["On the same scenes (object, orientation, camera): the scenes where one planner "
                      "succeeded and the other did not decide which is better; where McNemar's p is above "
                      "0.05 these trials cannot order the two (docs/reference.md#statistics).", "",
                      paired, ""]  # fmt: skip
        lines += ["Successes per object:", "", objects_table(trials), ""]
    for file, caption in figures:
        lines += [f"![{caption}]({file})", "", f"*{caption}*", ""]
    out.mkdir(parents=True, exist_ok=True)
    metrics = {"run": run_info, "reconstruction": summary, "paper_table_i": PAPER_TABLE_I,
               "grasps": grasps, "trials": trials}  # fmt: skip
    write_bytes_atomic(out / "metrics.json", json.dumps(_finite(metrics), indent=1, allow_nan=False).encode())
    report = out / "report.md"
    write_bytes_atomic(report, "\n".join(lines).encode())
    return report
