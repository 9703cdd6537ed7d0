r"""TSK order-0 fuzzy system of Eqs. 17-20 with the membership functions of Eq. 37.

The input is the sliding variable :math:`s` in degrees (Eq. 10). The rule outputs
:math:`D^i` and the estimate :math:`\hat p = D^T W(s)` are in degrees (the unit of the
disturbance :math:`p_k` of Eq. 9).

Eq. 37, as printed:

.. math::
    \mu_1 = \frac{1}{1 + e^{5(s+3)}},\quad
    \mu_2 = e^{-0.25(s+1.5)^2},\quad
    \mu_3 = e^{-0.25 s^2},\quad
    \mu_4 = e^{-0.25(s-1.5)^2},\quad
    \mu_5 = \frac{1}{1 + e^{-5(s-3)}}

The logistic members are evaluated in a form that never overflows, and for every finite
:math:`s` at least one member is bounded away from zero (:math:`\sum_i \mu_i > 0.1`), so the
normalisation of Eq. 20 is always defined.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

_exp = math.exp


def _logistic_of_neg(z: float) -> float:
    """Return :math:`1/(1+e^{z})` without overflow for any float ``z`` (including +-inf)."""
    if z >= 0.0:
        t = _exp(-z)
        return t / (1.0 + t)
    return 1.0 / (1.0 + _exp(z))


def mu1(s: float) -> float:
    r"""Eq. 37, :math:`\mu_1(s) = 1/(1 + e^{5(s+3)})` (s in degrees)."""
    return _logistic_of_neg(5.0 * (s + 3.0))


def mu2(s: float) -> float:
    r"""Eq. 37, :math:`\mu_2(s) = e^{-0.25(s+1.5)^2}` (s in degrees)."""
    x = s + 1.5
    return _exp(-0.25 * x * x)


def mu3(s: float) -> float:
    r"""Eq. 37, :math:`\mu_3(s) = e^{-0.25 s^2}` (s in degrees)."""
    return _exp(-0.25 * s * s)


def mu4(s: float) -> float:
    r"""Eq. 37, :math:`\mu_4(s) = e^{-0.25(s-1.5)^2}` (s in degrees)."""
    x = s - 1.5
    return _exp(-0.25 * x * x)


def mu5(s: float) -> float:
    r"""Eq. 37, :math:`\mu_5(s) = 1/(1 + e^{-5(s-3)})` (s in degrees)."""
    return _logistic_of_neg(-5.0 * (s - 3.0))


PAPER_MEMBERSHIPS: tuple[Callable[[float], float], ...] = (mu1, mu2, mu3, mu4, mu5)
"""The five membership functions of Eq. 37, in rule order."""


def paper_weights(s: float) -> list[float]:
    r"""Normalised firing strengths of Eq. 37 (Eq. 20), :math:`W_i = \mu_i / \sum_j \mu_j`.

    A fused, allocation-light version of ``[m(s) for m in PAPER_MEMBERSHIPS]`` followed by
    normalisation; used on the controller's hot path.

    Parameters
    ----------
    s : float
        Sliding variable [deg]; must be finite (not checked here).

    Returns
    -------
    list of float
        :math:`W(s)`, five values that sum to 1.
    """
    z = 5.0 * (s + 3.0)
    if z >= 0.0:
        t = _exp(-z)
        w1 = t / (1.0 + t)
    else:
        w1 = 1.0 / (1.0 + _exp(z))
    z = -5.0 * (s - 3.0)
    if z >= 0.0:
        t = _exp(-z)
        w5 = t / (1.0 + t)
    else:
        w5 = 1.0 / (1.0 + _exp(z))
    x = s + 1.5
    w2 = _exp(-0.25 * x * x)
    w3 = _exp(-0.25 * s * s)
    x = s - 1.5
    w4 = _exp(-0.25 * x * x)
    inv = 1.0 / (w1 + w2 + w3 + w4 + w5)
    return [w1 * inv, w2 * inv, w3 * inv, w4 * inv, w5 * inv]


class FuzzySystem:
    r"""TSK order-0 fuzzy system with normalised weights (Eqs. 18-20).

    .. math:: \hat p = \frac{\sum_i w_i D^i}{\sum_i w_i} = D^T W(s),
              \qquad W_i(s) = \frac{w_i(s)}{\sum_j w_j(s)}

    Only the rule antecedents (membership functions) live here; the consequents :math:`D`
    are state of the adaptive controller (Eq. 21).

    Parameters
    ----------
    memberships : sequence of callables, optional
        Membership functions :math:`\mu_i(s)` (s in degrees) returning values in [0, 1].
        Default: the five functions of Eq. 37, evaluated by the fused :func:`paper_weights`.
        Custom sets must keep :math:`\sum_i \mu_i(s) > 0` for every finite s.

    Raises
    ------
    ValueError
        If ``memberships`` is empty or contains something that is not callable.
    """

    def __init__(self, memberships: Sequence[Callable[[float], float]] | None = None) -> None:
        if memberships is None:
            self._memberships: tuple[Callable[[float], float], ...] = PAPER_MEMBERSHIPS
            self._weights: Callable[[float], list[float]] = paper_weights
        else:
            mems = tuple(memberships)
            if len(mems) == 0 or not all(callable(m) for m in mems):
                raise ValueError(
                    "memberships must be a non-empty sequence of callables float -> float"
                )
            self._memberships = mems
            self._weights = self._generic_weights
        self._n = len(self._memberships)

    @property
    def n_rules(self) -> int:
        """Number of rules :math:`N`."""
        return self._n

    @property
    def memberships(self) -> tuple[Callable[[float], float], ...]:
        """The membership functions, in rule order."""
        return self._memberships

    def _generic_weights(self, s: float) -> list[float]:
        mu = [m(s) for m in self._memberships]
        total = math.fsum(mu)
        if not (total > 0.0 and math.isfinite(total)):
            raise ValueError(f"membership sum must be positive and finite at s = {s!r}")
        inv = 1.0 / total
        return [x * inv for x in mu]

    def memberships_at(self, s: float) -> np.ndarray:
        r"""Raw firing strengths :math:`\mu_i(s)` (Eq. 37), shape (N,)."""
        s = _check_s(s)
        return np.array([m(s) for m in self._memberships])

    def weights_list(self, s: float) -> list[float]:
        """Normalised weights :math:`W(s)` (Eq. 20) as a list; ``s`` [deg] is not checked."""
        return self._weights(s)

    def weights(self, s: float) -> np.ndarray:
        """Normalised weights :math:`W(s)` (Eq. 20), shape (N,), summing to 1.

        Raises
        ------
        ValueError
            If ``s`` is not finite.
        """
        return np.array(self._weights(_check_s(s)))

    def estimate(self, d: Sequence[float], s: float) -> float:
        r"""TSK output :math:`\hat p = D^T W(s)` (Eq. 20) [deg]."""
        w = self._weights(_check_s(s))
        if len(d) != self._n:
            raise ValueError(f"d must have length N = {self._n}, got {len(d)}")
        return math.fsum(di * wi for di, wi in zip(d, w, strict=True))


def _check_s(s: float) -> float:
    x = float(s)
    if not math.isfinite(x):
        raise ValueError(f"s must be finite, got {x!r}")
    return x


__all__ = [
    "PAPER_MEMBERSHIPS",
    "FuzzySystem",
    "mu1",
    "mu2",
    "mu3",
    "mu4",
    "mu5",
    "paper_weights",
]
