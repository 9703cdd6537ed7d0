r"""Discrete-time ARX model of the PAM joint (Eq. 9) and its one-step predictor.

Units are those Table 1 was identified in: output :math:`y` in degrees, input :math:`u = \Delta P`
in kPa, disturbance :math:`p` in degrees (it adds directly to :math:`y_k`). Sample time 5 ms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

TABLE1_A: tuple[float, float] = (-1.9345, 0.9765)
"""Table 1 output coefficients :math:`(a_1, a_2)` [-]."""

TABLE1_B: tuple[float, float] = (0.0126, 0.0124)
"""Table 1 input coefficients :math:`(b_1, b_2)` [deg/kPa]."""


def as_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` naming ``name`` if not finite."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a finite real number, got {value!r}") from exc
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite real number, got {x!r}")
    return x


def as_finite_vector(
    name: str, values: Sequence[float], length: int | None = None, min_length: int = 1
) -> tuple[float, ...]:
    """Return ``values`` as a tuple of finite floats, checking its length.

    Raises
    ------
    ValueError
        If ``values`` is not a 1-D sequence of finite numbers, is shorter than ``min_length``
        or differs from ``length`` (when given). The message names ``name``.
    """
    arr = np.asarray(values, dtype=float) if not isinstance(values, str) else None
    if arr is None or arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of finite numbers, got {values!r}")
    if length is not None and arr.size != length:
        raise ValueError(f"{name} must have length {length}, got length {arr.size}")
    if arr.size < min_length:
        raise ValueError(f"{name} must have at least {min_length} element(s), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite numbers, got {values!r}")
    return tuple(float(x) for x in arr)


class ArxModel:
    r"""ARX(n, m) model of Eq. 9.

    .. math:: y_k = -\sum_{i=1}^{n} a_i\, y_{k-i} + \sum_{j=1}^{m} b_j\, u_{k-j} + p_k

    Parameters
    ----------
    a : sequence of float
        Output coefficients :math:`a_1 \dots a_n` [-]; default Table 1 (n = 2).
    b : sequence of float
        Input coefficients :math:`b_1 \dots b_m` [deg/kPa]; default Table 1 (m = 2).

    Raises
    ------
    ValueError
        If ``a`` or ``b`` is empty or contains a non-finite value.
    """

    def __init__(self, a: Sequence[float] = TABLE1_A, b: Sequence[float] = TABLE1_B) -> None:
        self._a = as_finite_vector("a", a)
        self._b = as_finite_vector("b", b)

    @property
    def a(self) -> tuple[float, ...]:
        r"""Output coefficients :math:`(a_1, \dots, a_n)` [-]."""
        return self._a

    @property
    def b(self) -> tuple[float, ...]:
        r"""Input coefficients :math:`(b_1, \dots, b_m)` [deg/kPa]."""
        return self._b

    @property
    def n(self) -> int:
        """Output order :math:`n`."""
        return len(self._a)

    @property
    def m(self) -> int:
        """Input order :math:`m`."""
        return len(self._b)

    @property
    def dc_gain(self) -> float:
        r"""Static gain :math:`\sum b_j / (1 + \sum a_i)` [deg/kPa] (0.595 for Table 1).

        ``math.inf`` if the model has a pole at :math:`z = 1`.
        """
        den = 1.0 + sum(self._a)
        return math.inf if den == 0.0 else sum(self._b) / den

    def __repr__(self) -> str:
        return f"ArxModel(a={self._a}, b={self._b})"

    def predict(self, y_past: Sequence[float], u_past: Sequence[float], p: float = 0.0) -> float:
        r"""One-step prediction of Eq. 9.

        .. math:: \hat y_k = -\sum_{i=1}^{n} a_i\, y_{k-i} + \sum_{j=1}^{m} b_j\, u_{k-j} + p_k

        Parameters
        ----------
        y_past : sequence of float
            :math:`(y_{k-1}, \dots, y_{k-n})`, newest first [deg]; exactly ``n`` values.
        u_past : sequence of float
            :math:`(u_{k-1}, \dots, u_{k-m})`, newest first [kPa]; exactly ``m`` values.
        p : float
            Disturbance :math:`p_k` [deg].

        Returns
        -------
        float
            :math:`y_k` [deg].
        """
        if len(y_past) != self.n:
            raise ValueError(f"y_past must have length n = {self.n}, got {len(y_past)}")
        if len(u_past) != self.m:
            raise ValueError(f"u_past must have length m = {self.m}, got {len(u_past)}")
        acc = p
        for ai, yi in zip(self._a, y_past, strict=True):
            acc -= ai * yi
        for bj, uj in zip(self._b, u_past, strict=True):
            acc += bj * uj
        return acc


class ArxPlant:
    r"""Stateful simulation of Eq. 9: apply :math:`u_k`, get :math:`y_{k+1}`.

    Parameters
    ----------
    model : ArxModel
        The plant coefficients.
    y_past : sequence of float, optional
        Initial outputs :math:`(y_0, y_{-1}, \dots, y_{1-n})`, newest first [deg]; the first one
        is the current output :attr:`y`. Default all zero.
    u_past : sequence of float, optional
        Initial inputs :math:`(u_{-1}, \dots, u_{1-m})`, newest first [kPa], ``m - 1`` values.
        Default all zero.
    """

    def __init__(
        self,
        model: ArxModel | None = None,
        y_past: Sequence[float] | None = None,
        u_past: Sequence[float] | None = None,
    ) -> None:
        self.model = model if model is not None else ArxModel()
        n, m = self.model.n, self.model.m
        self._y = list(as_finite_vector("y_past", y_past, n)) if y_past is not None else [0.0] * n
        if u_past is None:
            self._u = [0.0] * (m - 1)
        elif m == 1:
            self._u = []
        else:
            self._u = list(as_finite_vector("u_past", u_past, m - 1))

    @property
    def y(self) -> float:
        """Current output :math:`y_k` [deg]."""
        return self._y[0]

    def step(self, u: float, p: float = 0.0) -> float:
        r"""Apply :math:`u_k` [kPa] with disturbance :math:`p_{k+1}` [deg]; return :math:`y_{k+1}`.

        .. math:: y_{k+1} = -\sum_{i=1}^{n} a_i y_{k+1-i} + \sum_{j=1}^{m} b_j u_{k+1-j} + p_{k+1}
        """
        u_all = [u, *self._u]
        y_next = self.model.predict(self._y, u_all, p)
        self._y = [y_next, *self._y[:-1]]
        self._u = u_all[:-1]
        return y_next


__all__ = ["TABLE1_A", "TABLE1_B", "ArxModel", "ArxPlant"]
