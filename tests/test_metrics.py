"""Classifier metrics against independent references (scipy's Mann-Whitney U, direct counts)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from learn.metrics import auroc, roc_curve


@pytest.mark.parametrize("decimals", [0, 1, 2])
@pytest.mark.parametrize("seed", [0, 1])
def test_auroc_equals_the_mann_whitney_statistic_with_ties(seed, decimals):
    rng = np.random.default_rng(seed)
    labels = rng.uniform(size=500) < 0.3
    scores = np.round(np.clip(0.2 * labels + rng.uniform(size=500), 0, 1), decimals)
    assert len(np.unique(scores)) < 120  # many ties
    u = mannwhitneyu(scores[labels], scores[~labels]).statistic
    assert auroc(scores, labels) == pytest.approx(u / (labels.sum() * (~labels).sum()), abs=1e-12)


def test_auroc_of_tied_or_one_class_scores():
    labels = np.arange(10) < 4
    assert auroc(np.full(10, 0.3), labels) == 0.5
    assert math.isnan(auroc(np.linspace(0, 1, 10), np.ones(10, dtype=bool)))


def test_roc_curve_points_are_the_rates_at_every_distinct_score():
    rng = np.random.default_rng(3)
    labels = rng.uniform(size=300) < 0.4
    scores = np.round(0.3 * labels + rng.uniform(size=300), 1)
    fpr, tpr = roc_curve(scores, labels)
    expected = [(0.0, 0.0)] + [
        ((scores[~labels] >= t).mean(), (scores[labels] >= t).mean())
        for t in np.unique(scores)[::-1]
    ]
    np.testing.assert_allclose(np.stack([fpr, tpr], axis=1), expected, atol=1e-12)
    assert np.trapezoid(tpr, fpr) == pytest.approx(auroc(scores, labels), abs=1e-12)


def test_fpr_threshold_is_the_lowest_within_the_rate():
    from learn.metrics import fpr_threshold

    neg = np.linspace(0.1, 1.0, 10)
    probs = np.concatenate([neg, [0.95, 0.5, 0.05]])
    labels = np.r_[np.zeros(10, bool), np.ones(3, bool)]
    r = fpr_threshold(probs, labels, max_fpr=0.1)  # one negative of ten may pass
    assert 0.9 < r.threshold <= np.nextafter(0.9, 1.0) and r.fpr == pytest.approx(0.1)
    assert r.recall == pytest.approx(1 / 3)
    assert fpr_threshold(probs, labels, max_fpr=0.0).fpr == 0.0
    assert fpr_threshold(probs, labels, max_fpr=0.0).threshold > 1.0
