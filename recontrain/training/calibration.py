"""Calibration of a trained grasp classifier on the validation split: Platt scaling of its logits, and the
decision threshold of the best validation F1. Trained with the classes weighed alike, a classifier's raw
sigmoid overstates success wherever successes are the minority; the planner's acceptance rule (h > 0.6,
docs/reference.md#synthesis) needs h to be a probability."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy import optimize
from sklearn import metrics
from torch.utils.data import DataLoader, Dataset

from recontrain.models.grasp_net import GraspNet
from recontrain.training.checkpoints import save_checkpoint
from recontrain.training.losses import forward_of, to_device


@dataclass(frozen=True)
class Calibration:
    a: float
    b: float
    """The probability of success is sigmoid(a * logit + b)."""
    threshold: float
    """The calibrated probability above which the validation F1 is highest."""
    val_f1: float
    val_ece_raw: float
    """Expected calibration error of the raw sigmoid on the validation attempts (10 equal-width bins)."""
    val_ece: float
    """... and of the calibrated probabilities."""


def fit_platt(logits: np.ndarray, labels: np.ndarray) -> tuple[float, float]:
    """(a, b) minimising the cross-entropy of sigmoid(a * logit + b) against the labels (a convex problem,
    by L-BFGS); Platt's smoothed targets keep a separable split finite."""
    z, y = np.asarray(logits, np.float64), np.asarray(labels, np.float64)
    pos, neg = y.sum(), len(y) - y.sum()
    t = np.where(y > 0.5, (pos + 1) / (pos + 2), 1 / (neg + 2))

    def nll(w: np.ndarray) -> tuple[float, np.ndarray]:
        u = w[0] * z + w[1]
        loss = np.logaddexp(0.0, u) - t * u  # -t log sigmoid(u) - (1 - t) log(1 - sigmoid(u))
        grad = 1 / (1 + np.exp(-u)) - t
        return float(loss.mean()), np.array([(grad * z).mean(), grad.mean()])

    w = optimize.minimize(nll, np.array([1.0, 0.0]), jac=True, method="L-BFGS-B").x
    return float(w[0]), float(w[1])


def expected_calibration_error(probs: np.ndarray, labels: np.ndarray, bins: int = 10) -> float:
    """Over equal-width bins, the attempt-weighted mean |observed success rate - mean probability|."""
    probs, y = np.asarray(probs, np.float64), np.asarray(labels, np.float64)
    which = np.clip((probs * bins).astype(int), 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    gap = np.abs(np.bincount(which, y, bins) - np.bincount(which, probs, bins))
    return float(gap.sum() / max(count.sum(), 1))


def best_threshold(probs: np.ndarray, labels: np.ndarray) -> tuple[float, float]:
    """(threshold, F1) of the threshold on `probs` with the highest F1, predicting success at p >= t;
    scikit-learn's precision-recall curve, which keeps tied probabilities on one side of every threshold."""
    precision, recall, thresholds = metrics.precision_recall_curve(np.asarray(labels).astype(bool), probs)
    f1 = 2 * precision[:-1] * recall[:-1] / np.maximum(precision[:-1] + recall[:-1], 1e-12)
    k = int(np.argmax(f1))
    return float(thresholds[k]), float(f1[k])


@torch.no_grad()
def logits_of(name: str, net: GraspNet, data: Dataset, device: torch.device) -> tuple[np.ndarray, np.ndarray]:
    """The net's logits and the labels of every attempt of `data` (clouds batched with their attempts)."""
    net.eval()
    logits, labels = [], []
    for batch in DataLoader(data, batch_size=16, collate_fn=getattr(data, "collate", None)):
        batch = to_device(batch, device)
        logits.append(forward_of(name, net, batch).float().cpu())
        labels.append(batch["label"].cpu())
    return torch.cat(logits).numpy(), torch.cat(labels).numpy()


def calibrate(name: str, net: GraspNet, val_set: Dataset, device: torch.device) -> Calibration:
    """Fit the net's Platt scaling and threshold on the validation attempts and set them in its buffers."""
    z, y = logits_of(name, net, val_set, device)
    a, b = fit_platt(z, y)
    probs = 1 / (1 + np.exp(-(a * z + b)))
    threshold, f1 = best_threshold(probs, y)
    raw = 1 / (1 + np.exp(-z))
    net.platt.copy_(torch.tensor([a, b]))
    net.threshold.copy_(torch.tensor(threshold))
    ece_raw, ece = expected_calibration_error(raw, y), expected_calibration_error(probs, y)
    return Calibration(a, b, threshold, f1, ece_raw, ece)


def calibrate_checkpoint(
    name: str, path: Path, net: GraspNet, val_set: Dataset, device: torch.device, ckpt: dict | None = None
) -> Calibration:
    """Calibrate the weights of checkpoint `path` (best.pt; `ckpt`, its contents when the caller has read
    them) and write them back with their calibration."""
    ckpt = torch.load(path, map_location=device, weights_only=False) if ckpt is None else ckpt
    net.load_state_dict(ckpt["model"])
    calibration = calibrate(name, net, val_set, device)
    ckpt["model"] = net.state_dict()
    ckpt["calibration"] = asdict(calibration)
    save_checkpoint(ckpt, path)
    return calibration
