"""Criterion 1 of issue 3: the incremental model (43)-(49) and the prediction matrices (50)-(52)."""

from __future__ import annotations

import numpy as np
import pytest

from mjformation.mpc.model import (
    PredictionModel,
    discrete_double_integrator,
    incremental_model,
)


def test_discrete_model_is_the_printed_one() -> None:
    Ad, Bd, Cd = discrete_double_integrator(0.02)
    Ad_paper = np.eye(6)
    Ad_paper[0, 1] = Ad_paper[2, 3] = Ad_paper[4, 5] = 0.02
    Bd_paper = np.zeros((6, 3))
    for axis in range(3):
        Bd_paper[2 * axis, axis] = 0.0002
        Bd_paper[2 * axis + 1, axis] = 0.02
    Cd_paper = np.zeros((3, 6))
    Cd_paper[[0, 1, 2], [0, 2, 4]] = 1.0
    np.testing.assert_allclose(Ad, Ad_paper, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Bd, Bd_paper, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(Cd, Cd_paper)


def test_first_block_of_G() -> None:
    model = PredictionModel.build(0.02, 70, 5)
    assert model.G.shape == (210, 15)
    assert model.Phi.shape == (210, 9)
    np.testing.assert_allclose(model.G[:3, :3], 0.0002 * np.eye(3), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(model.G[:3, 3:], 0.0)


@pytest.mark.parametrize(("Ts", "N", "M"), [(0.02, 70, 5), (0.05, 12, 12), (0.01, 9, 1)])
def test_predictions_match_step_by_step_simulation(Ts: float, N: int, M: int) -> None:
    rng = np.random.default_rng(7)
    model = PredictionModel.build(Ts, N, M)
    At, Bt, Ct = incremental_model(Ts)
    Ad, Bd, Cd = discrete_double_integrator(Ts)
    for _ in range(5):
        x_prev = rng.normal(size=6)
        u_prev = rng.normal(size=3)
        x = Ad @ x_prev + Bd @ u_prev
        xi = np.concatenate([x - x_prev, Cd @ x])
        dU = rng.normal(size=3 * M)
        # incremental model (45), du = 0 after the control horizon
        ys, state = [], xi.copy()
        for j in range(N):
            du = dU[3 * j : 3 * j + 3] if j < M else np.zeros(3)
            state = At @ state + Bt @ du
            ys.append(Ct @ state)
        np.testing.assert_allclose(model.positions(xi, dU), np.array(ys), rtol=0, atol=1e-12)
        # and the absolute model (42) driven by u = u(k-1) + cumulative du
        u_abs = model.inputs(u_prev, dU)
        ys_abs, state6 = [], x.copy()
        for j in range(N):
            state6 = Ad @ state6 + Bd @ u_abs[min(j, M - 1)]
            ys_abs.append(Cd @ state6)
        np.testing.assert_allclose(model.positions(xi, dU), np.array(ys_abs), rtol=0, atol=1e-12)
