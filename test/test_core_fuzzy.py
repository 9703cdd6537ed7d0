"""Eq. 37 memberships and the normalised TSK weights of Eqs. 19-20."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from pam_control.core.fuzzy import (
    PAPER_MEMBERSHIPS,
    FuzzySystem,
    mu1,
    mu2,
    mu3,
    mu4,
    mu5,
    paper_weights,
)

E = math.exp


@pytest.mark.parametrize(
    ("s", "expected"),
    [
        # hand-computed from Eq. 37 as printed
        (0.0, (1 / (1 + E(15)), E(-0.5625), 1.0, E(-0.5625), 1 / (1 + E(15)))),
        (-3.0, (0.5, E(-0.5625), E(-2.25), E(-5.0625), 1 / (1 + E(30)))),
        (3.0, (1 / (1 + E(30)), E(-5.0625), E(-2.25), E(-0.5625), 0.5)),
        (1.5, (1 / (1 + E(22.5)), E(-2.25), E(-0.5625), 1.0, 1 / (1 + E(7.5)))),
        (-1.5, (1 / (1 + E(7.5)), 1.0, E(-0.5625), E(-2.25), 1 / (1 + E(22.5)))),
        (-4.0, (1 / (1 + E(-5)), E(-1.5625), E(-4.0), E(-7.5625), 1 / (1 + E(35)))),
    ],
)
def test_memberships_at_hand_computed_points(s: float, expected: tuple) -> None:
    got = [m(s) for m in PAPER_MEMBERSHIPS]
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-300)
    fs = FuzzySystem()
    np.testing.assert_allclose(fs.memberships_at(s), expected, rtol=1e-12)
    np.testing.assert_allclose(fs.weights(s), np.array(expected) / sum(expected), rtol=1e-12)


def test_symmetry() -> None:
    for s in np.linspace(-10, 10, 81):
        assert mu1(s) == pytest.approx(mu5(-s), rel=1e-12)
        assert mu2(s) == pytest.approx(mu4(-s), rel=1e-12)
        assert mu3(s) == mu3(-s)


def test_weights_sum_to_one_and_are_bounded() -> None:
    fs = FuzzySystem()
    for s in np.linspace(-50.0, 50.0, 20001):
        mu = [m(s) for m in PAPER_MEMBERSHIPS]
        assert sum(mu) > 0.1  # the normalisation can never divide by ~0
        w = fs.weights(s)
        assert w.sum() == pytest.approx(1.0, abs=1e-12)
        assert np.all(w >= 0.0) and np.all(w <= 1.0)
        assert paper_weights(s) == pytest.approx(list(w), abs=1e-15)


@pytest.mark.parametrize("s", [1e6, -1e6, 1e154, -1e200, 1.7e308, -1.7e308, 710.0, -710.0])
def test_extreme_s_no_warnings(s: float) -> None:
    fs = FuzzySystem()
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        w = fs.weights(s)
        mu = fs.memberships_at(s)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(mu))
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    expected = np.zeros(5)
    expected[4 if s > 0 else 0] = 1.0
    np.testing.assert_array_equal(w, expected)


def test_estimate_is_dot_product() -> None:
    fs = FuzzySystem()
    d = [1.0, -2.0, 0.5, 3.0, -1.0]
    for s in (-5.0, -0.3, 0.0, 2.0, 8.0):
        assert fs.estimate(d, s) == pytest.approx(float(np.dot(d, fs.weights(s))), abs=1e-15)
    # D = p*1 reproduces p for every s (the ideal vector used with Eq. 29)
    for s in np.linspace(-20, 20, 41):
        assert fs.estimate([0.7] * 5, s) == pytest.approx(0.7, abs=1e-15)
    with pytest.raises(ValueError, match="length"):
        fs.estimate([1.0, 2.0], 0.0)


def test_non_finite_s_raises() -> None:
    fs = FuzzySystem()
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="finite"):
            fs.weights(bad)


def test_custom_memberships() -> None:
    fs = FuzzySystem([lambda s: 1.0, lambda s: 3.0])
    assert fs.n_rules == 2
    np.testing.assert_allclose(fs.weights(0.0), [0.25, 0.75])
    with pytest.raises(ValueError, match="memberships"):
        FuzzySystem([])
    with pytest.raises(ValueError, match="memberships"):
        FuzzySystem([1.0])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="membership sum"):
        FuzzySystem([lambda s: 0.0]).weights(0.0)
