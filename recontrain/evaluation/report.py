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
import matplotlib.pyplot as plt
import numpy as np
import trimesh

from recongen.meshes.scene import MeshScene
from recongen.store.records import write_bytes_atomic
from recontrain.evaluation.held_out import GRASP_MODELS, METRICS, Reconstruction
from recontrain.planning.trial_report import objects_table, save_figure, trials_table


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


def grasp_table(grasps: dict[str, dict[str, Any]]) -> str:
    lines = ["| classifier | F1 | precision | recall | accuracy | ROC-AUC | test attempts (successes) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, s in grasps.items():
        auc = "n/a" if math.isnan(s["roc_auc"]) else f"{s['roc_auc']:.3f}"
        lines.append(f"| {name} | {s['f1']:.3f} | {s['precision']:.3f} | {s['recall']:.3f} | "
                     f"{s['accuracy']:.3f} | {auc} | {s['samples']} ({s['positives']}) |")  # fmt: skip
    if grasps:
        s = next(iter(grasps.values()))
        rate = success_rate(s)
        lines.append(f"| reference: every attempt called a success | {all_positive_f1(s):.3f} | {rate:.3f} | "
                     f"1.000 | {rate:.3f} | 0.500 | {s['samples']} ({s['positives']}) |")  # fmt: skip
    return "\n".join(lines)


def success_rate(scores: dict[str, Any]) -> float:
    """The share of the test attempts that succeeded."""
    return scores["positives"] / max(scores["samples"], 1)


def all_positive_f1(scores: dict[str, Any]) -> float:
    """F1 of calling every test attempt a success, 2p / (1 + p) at success rate p: the F1 that takes no
    classifier at all, to read the classifiers' F1 at threshold 0.5 against."""
    p = success_rate(scores)
    return 2 * p / (1 + p)


def f1_figure(grasps: dict[str, dict[str, Any]], path: Path) -> None:
    names = [n for n in GRASP_MODELS if n in grasps]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.bar([n.replace("grasp-", "") for n in names], [grasps[n]["f1"] for n in names], color="#4c72b0")
    if names:
        ax.axhline(
            all_positive_f1(grasps[names[0]]), color="k", ls="--", lw=1, label="every attempt a success"
        )
        ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("F1 at 0.5")
    ax.set_ylim(0, 1)
    ax.set_title("Grasp success classifiers on the test grasps (cf. Fig. 4)")
    save_figure(fig, path, 120)


def calibration_figure(grasps: dict[str, dict[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    for name, s in grasps.items():
        c = s["calibration"]
        ax.plot(c["predicted"], c["observed"], "o-", label=name.replace("grasp-", ""))
    ax.set_xlabel("predicted success probability")
    ax.set_ylabel("observed success rate")
    ax.legend(fontsize=8)
    save_figure(fig, path, 120)


PICTURE_HALF = 0.75
"""Half-side of the gallery's pictures (object frame): the cloud fills +-0.49, a completed back a bit more."""


def shade(mesh: trimesh.Trimesh | None, size: int = 160, box: float = PICTURE_HALF) -> np.ndarray:
    """A ray-cast, Lambert-shaded picture of a mesh (orthographic, from the camera side turned 40 degrees
    about y, so the completed back shows), white where the rays miss."""
    img = np.ones((size, size))
    if mesh is None:
        return img
    a = np.radians(40)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    u, v = np.meshgrid(np.linspace(-box, box, size), np.linspace(box, -box, size))
    origins = np.stack([u, -v, np.full_like(u, -2.0)], -1) @ rot.T  # image up is -y (camera convention)
    dirs = np.broadcast_to(np.array([0.0, 0.0, 1.0]) @ rot.T, origins.shape)
    t, normals = MeshScene(mesh.vertices, mesh.faces).cast(origins, np.ascontiguousarray(dirs))
    light = -np.array([0.3, 0.5, 1.0]) @ rot.T
    light /= np.linalg.norm(light)
    hit = np.isfinite(t)
    img[hit] = 0.15 + 0.8 * np.abs(normals[hit] @ light)
    return img


def gallery_figure(examples: list[Reconstruction], truths: dict[str, trimesh.Trimesh], path: Path) -> None:
    """Rows of test objects: the input cloud, PointSDF, VoxelCNN and the true mesh."""
    ids = list(dict.fromkeys(e.view.mesh.mesh_id for e in examples))
    fig, axes = plt.subplots(len(ids), 4, figsize=(8, 2.1 * len(ids)), squeeze=False)
    for row, mesh_id in enumerate(ids):
        mine = {e.model: e for e in examples if e.view.mesh.mesh_id == mesh_id}
        cloud = next(iter(mine.values())).view.points
        axes[row, 0].scatter(cloud[:, 0], -cloud[:, 1], s=0.5, c=cloud[:, 2], cmap="viridis")
        axes[row, 0].set_xlim(-PICTURE_HALF, PICTURE_HALF)
        axes[row, 0].set_ylim(-PICTURE_HALF, PICTURE_HALF)
        axes[row, 0].set_ylabel(mesh_id.rsplit("/", 1)[-1], fontsize=8)
        for col, (model, mesh) in enumerate(
            [("pointsdf", mine.get("pointsdf")), ("voxelcnn", mine.get("voxelcnn")), ("truth", None)], start=1
        ):
            picture = shade(truths[mesh_id] if model == "truth" else (mesh.mesh if mesh else None))
            axes[row, col].imshow(picture, cmap="gray", vmin=0, vmax=1)
            if mesh is not None:
                axes[row, col].set_xlabel(f"IoU {mesh.metrics['iou']:.2f}", fontsize=8)
        for col, title in enumerate(["cloud (camera view)", "PointSDF", "VoxelCNN", "true mesh"]):
            axes[0, col].set_title(title, fontsize=9)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_aspect("equal")
    save_figure(fig, path, 110)


def slice_figure(slices: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    """The learned SDF on y = 0 with its zero level (black) and the true surface (white, dashed)."""
    fig, axes = plt.subplots(1, len(slices), figsize=(3 * len(slices), 3.2), squeeze=False)
    for ax, (mesh_id, s) in zip(axes[0], slices.items(), strict=True):
        ext = [s["x"][0], s["x"][-1], s["z"][0], s["z"][-1]]
        lim = float(np.abs(s["learned"]).max()) or 1.0
        ax.imshow(s["learned"], origin="lower", extent=ext, cmap="RdBu", vmin=-lim, vmax=lim)
        ax.contour(s["x"], s["z"], s["learned"], [0.0], colors="k", linewidths=1)
        ax.contour(s["x"], s["z"], s["true"], [0.0], colors="w", linewidths=1, linestyles="--")
        ax.set_title(mesh_id.rsplit("/", 1)[-1], fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("z (away from the camera)")
    save_figure(fig, path, 110)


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
        lines += ["## Grasp success classifiers (cf. Fig. 4)", "", grasp_table(grasps), ""]
    if trials:
        lines += ["## Simulated grasp trials on held-out objects (cf. Fig. 7)", "",
                  "Each object rests on the table in a few orientations, each seen by the high and the low "
                  "camera; each planner plans the whole arm-hand configuration for that cloud, which is set "
                  "in pybullet (no motion planner), closed and lifted 15 cm. Penetration: a robot point "
                  "deeper than 3 mm inside the true mesh; path: the straight joint-space line from the "
                  "parked arm.", "", trials_table(trials), "", "Successes per object:", "",
                  objects_table(trials), ""]  # fmt: skip
    for file, caption in figures:
        lines += [f"![{caption}]({file})", "", f"*{caption}*", ""]
    out.mkdir(parents=True, exist_ok=True)
    metrics = {"run": run_info, "reconstruction": summary, "paper_table_i": PAPER_TABLE_I,
               "grasps": grasps, "trials": trials}  # fmt: skip
    write_bytes_atomic(out / "metrics.json", json.dumps(_finite(metrics), indent=1, allow_nan=False).encode())
    report = out / "report.md"
    write_bytes_atomic(report, "\n".join(lines).encode())
    return report
