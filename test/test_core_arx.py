"""ARX model of Eq. 9 and its one-step predictor."""

from __future__ import annotations

import math

import pytest

from pam_control.core.arx import TABLE1_A, TABLE1_B, ArxModel, ArxPlant


def test_defaults_are_table1_and_dc_gain() -> None:
    model = ArxModel()
    assert model.a == TABLE1_A == (-1.9345, 0.9765)
    assert model.b == TABLE1_B == (0.0126, 0.0124)
    assert (model.n, model.m) == (2, 2)
    assert model.dc_gain == pytest.approx(0.025 / 0.042, rel=1e-12)
    assert round(model.dc_gain, 3) == 0.595


def test_predict_is_eq9() -> None:
    model = ArxModel()
    y1, y2, u1, u2, p = 3.0, 2.5, 40.0, 38.0, 0.2
    expected = 1.9345 * y1 - 0.9765 * y2 + 0.0126 * u1 + 0.0124 * u2 + p
    assert model.predict([y1, y2], [u1, u2], p) == pytest.approx(expected, abs=1e-15)


def test_general_orders() -> None:
    model = ArxModel(a=(-0.5, 0.1, 0.02), b=(2.0,))
    assert (model.n, model.m) == (3, 1)
    assert model.predict([1.0, 2.0, 3.0], [4.0]) == pytest.approx(
        0.5 * 1.0 - 0.1 * 2.0 - 0.02 * 3.0 + 2.0 * 4.0
    )
    plant = ArxPlant(model, y_past=[1.0, 2.0, 3.0])
    assert plant.y == 1.0
    assert plant.step(4.0) == pytest.approx(model.predict([1.0, 2.0, 3.0], [4.0]))


def test_plant_matches_recursion_and_dc_gain() -> None:
    model = ArxModel()
    plant = ArxPlant(model)
    ys = [0.0, 0.0]
    us = [0.0, 0.0]
    for k in range(5000):
        u = 10.0
        y_next = plant.step(u, p=0.0)
        ref = -model.a[0] * ys[-1] - model.a[1] * ys[-2] + model.b[0] * u + model.b[1] * us[-1]
        assert y_next == pytest.approx(ref, abs=1e-12), k
        ys.append(y_next)
        us.append(u)
    assert plant.y == pytest.approx(10.0 * model.dc_gain, rel=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"a": ()}, "a"),
        ({"b": []}, "b"),
        ({"a": (math.nan, 0.9)}, "a"),
        ({"b": (0.01, math.inf)}, "b"),
        ({"a": [[1.0, 2.0]]}, "a"),
    ],
)
def test_invalid_coefficients(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name} "):
        ArxModel(**kwargs)


def test_predict_wrong_lengths() -> None:
    model = ArxModel()
    with pytest.raises(ValueError, match="y_past"):
        model.predict([1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="u_past"):
        model.predict([1.0, 2.0], [0.0])
    with pytest.raises(ValueError, match="y_past"):
        ArxPlant(model, y_past=[1.0])
