"""compute_gae against hand-worked numbers: plain rollout, a terminated step, a truncated (time-out) step."""

from __future__ import annotations

import pytest
import torch

from g1stack.train.ppo.gae import compute_gae

GAMMA, LAM = 0.9, 0.8  # gamma·lambda = 0.72
REWARDS = [1.0, 2.0, 3.0]
VALUES = [0.5, 1.0, 1.5]
LAST_VALUE = 2.0


def _gae(dones: list[bool], bootstrap: list[float] | None = None) -> tuple[list[float], list[float]]:
    r = torch.tensor(REWARDS)[:, None]
    v = torch.tensor(VALUES, dtype=torch.float64)[:, None]
    d = torch.tensor(dones)[:, None]
    b = None if bootstrap is None else torch.tensor(bootstrap)[:, None]
    adv, ret = compute_gae(r, v, d, b, torch.tensor([LAST_VALUE], dtype=torch.float64), GAMMA, LAM)
    return adv[:, 0].tolist(), ret[:, 0].tolist()


def test_no_episode_end() -> None:
    # delta_2 = 3 + 0.9·2.0 - 1.5 = 3.3        A_2 = 3.3
    # delta_1 = 2 + 0.9·1.5 - 1.0 = 2.35       A_1 = 2.35 + 0.72·3.3   = 4.726
    # delta_0 = 1 + 0.9·1.0 - 0.5 = 1.4        A_0 = 1.4  + 0.72·4.726 = 4.80272
    adv, ret = _gae([False, False, False])
    assert adv == pytest.approx([4.80272, 4.726, 3.3], abs=1e-12)
    assert ret == pytest.approx([5.30272, 5.726, 4.8], abs=1e-12)  # A + V


def test_terminated_step_cuts_value_and_recursion() -> None:
    # done at t=1, no bootstrap: delta_1 = 2 - 1.0 = 1.0, A_1 = 1.0 (A_2 not carried back)
    # A_0 = 1.4 + 0.72·1.0 = 2.12; t=2 starts a new episode, unchanged: A_2 = 3.3
    adv, ret = _gae([False, True, False])
    assert adv == pytest.approx([2.12, 1.0, 3.3], abs=1e-12)
    assert ret == pytest.approx([2.62, 2.0, 4.8], abs=1e-12)


def test_truncated_step_bootstraps_from_the_final_state_value() -> None:
    # time-out at t=1 with V(final state) = 4.0: delta_1 = 2 + 0.9·4.0 - 1.0 = 4.6, A_1 = 4.6
    # A_0 = 1.4 + 0.72·4.6 = 4.712
    adv, ret = _gae([False, True, False], bootstrap=[0.0, 4.0, 0.0])
    assert adv == pytest.approx([4.712, 4.6, 3.3], abs=1e-12)
    assert ret == pytest.approx([5.212, 5.6, 4.8], abs=1e-12)


def test_envs_are_independent_and_lambda_limits() -> None:
    # The three cases above as three envs of one batch give the same columns (no mixing across envs).
    r = torch.tensor(REWARDS)[:, None].repeat(1, 3)
    v = torch.tensor(VALUES)[:, None].repeat(1, 3)
    d = torch.tensor([[False, False, False], [False, True, True], [False, False, False]])
    b = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 4.0], [0.0, 0.0, 0.0]])
    adv, _ = compute_gae(r, v, d, b, torch.full((3,), LAST_VALUE), GAMMA, LAM)
    expected = torch.tensor([[4.80272, 2.12, 4.712], [4.726, 1.0, 4.6], [3.3, 3.3, 3.3]])
    torch.testing.assert_close(adv, expected)
    # lambda = 1: returns are discounted sums bootstrapped at the end: R_0 = 1 + 0.9·2 + 0.81·3 + 0.729·2 = 6.688
    _, ret1 = compute_gae(r[:, :1], v[:, :1], d[:, :1] & False, None, torch.tensor([LAST_VALUE]), GAMMA, 1.0)
    assert ret1[0, 0].item() == pytest.approx(6.688, abs=1e-6)
    # lambda = 0: one-step TD targets: R_t = r_t + 0.9·V_{t+1} -> [1.9, 3.35, 4.8]
    _, ret0 = compute_gae(r[:, :1], v[:, :1], d[:, :1] & False, None, torch.tensor([LAST_VALUE]), GAMMA, 0.0)
    assert ret0[:, 0].tolist() == pytest.approx([1.9, 3.35, 4.8], abs=1e-6)


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match="one shape"):
        compute_gae(torch.zeros(3, 2), torch.zeros(3, 1), torch.zeros(3, 2), None, torch.zeros(2), 0.9, 0.9)
    with pytest.raises(ValueError, match="last_values"):
        compute_gae(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 2), None, torch.zeros(3), 0.9, 0.9)
