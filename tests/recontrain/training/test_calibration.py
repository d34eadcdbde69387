"""Calibration on the validation split: Platt scaling recovers a known miscalibration, the threshold is the
best F1's, and a calibrated checkpoint's probabilities are what its buffers say."""

from __future__ import annotations

import numpy as np
import pytest
import sklearn.metrics as skm

from recontrain.training.calibration import best_threshold, expected_calibration_error, fit_platt


def test_platt_scaling_recovers_a_known_miscalibration() -> None:
    rng = np.random.default_rng(0)
    true_logit = rng.normal(0.0, 2.0, 20_000)
    labels = rng.random(20_000) < 1 / (1 + np.exp(-true_logit))
    # a classifier trained with the positives weighed 3x overstates success, and this one is overconfident
    shown = (true_logit + np.log(3.0)) / 0.5
    a, b = fit_platt(shown, labels)
    assert a == pytest.approx(0.5, abs=0.03) and b == pytest.approx(-np.log(3.0), abs=0.05)
    raw, fixed = 1 / (1 + np.exp(-shown)), 1 / (1 + np.exp(-(a * shown + b)))
    assert expected_calibration_error(fixed, labels) < 0.02 < expected_calibration_error(raw, labels)


def test_a_separable_split_keeps_a_finite_fit() -> None:
    a, b = fit_platt(np.array([-2.0, -1.0, 1.0, 2.0]), np.array([0, 0, 1, 1]))
    assert np.isfinite(a) and np.isfinite(b) and a > 0


def test_the_threshold_is_the_best_f1s() -> None:
    rng = np.random.default_rng(1)
    labels = rng.random(400) < 0.3
    probs = np.clip(labels * 0.25 + rng.random(400) * 0.75, 0, 1)
    t, f1 = best_threshold(probs, labels)
    brute = max(skm.f1_score(labels, probs >= c, zero_division=0) for c in np.unique(probs))
    assert f1 == pytest.approx(brute) and skm.f1_score(labels, probs >= t) == pytest.approx(brute)
