"""EmpiricalNormalizer: exact running moments (Chan merge), when it updates, and its saved state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from g1stack.train.ppo.normalizer import EmpiricalNormalizer


def _col(*values: float) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float32)[:, None]


def test_two_batches_give_the_exact_mean_and_population_variance() -> None:
    norm = EmpiricalNormalizer(1)
    norm.update(_col(1, 2, 3))
    # [1, 2, 3]: mean 2, var ((1)² + 0 + (1)²) / 3 = 2/3
    assert norm.count.item() == 3
    assert norm.mean64.item() == pytest.approx(2.0, abs=1e-15)
    assert norm.var.item() == pytest.approx(2.0 / 3.0, abs=1e-15)
    norm.update(_col(4, 5))
    # [1..5]: mean 3, var (4 + 1 + 0 + 1 + 4) / 5 = 2. Chan merge: delta = 4.5 - 2 = 2.5, n = 3, m = 2, tot = 5,
    # var = (3·2/3 + 2·0.25 + 2.5²·3·2/5) / 5 = (2 + 0.5 + 7.5) / 5 = 2.
    assert norm.count.item() == 5
    assert norm.mean64.item() == pytest.approx(3.0, abs=1e-15)
    assert norm.var.item() == pytest.approx(2.0, abs=1e-15)
    assert norm.std.item() == pytest.approx(2.0**0.5, rel=1e-7)
    # forward: (x - 3) / (sqrt(2) + 0.01); x = 3 + 1.4242... gives exactly 1
    x = _col(3.0, 3.0 + 2.0**0.5 + 0.01, 0.0)
    out = norm(x)[:, 0]
    assert out.tolist() == pytest.approx([0.0, 1.0, -3.0 / (2.0**0.5 + 0.01)], rel=1e-6, abs=1e-6)


def test_merging_many_batches_matches_the_moments_of_all_the_data() -> None:
    rng = np.random.default_rng(1)
    # Large offset, small spread: a float32 accumulator would lose most digits of the variance here.
    batches = [1e4 + rng.normal(size=(n, 3)) * [1.0, 0.1, 5.0] for n in (7, 1, 40, 13)]
    norm = EmpiricalNormalizer(3)
    for batch in batches:
        norm.update(torch.from_numpy(batch))
    data = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean64.numpy(), data.mean(axis=0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(norm.var64.numpy(), data.var(axis=0), rtol=1e-9)
    assert norm.count.item() == 61


def test_no_update_in_eval_mode_when_frozen_or_past_until() -> None:
    norm = EmpiricalNormalizer(1)
    norm.eval()
    norm.update(_col(1, 2, 3))
    assert norm.count.item() == 0 and norm.mean.item() == 0.0 and norm.std.item() == 1.0
    norm.train()
    norm.frozen = True
    norm.update(_col(1, 2, 3))
    assert norm.count.item() == 0
    # until=4: the batch that starts below the limit is merged whole (count 3 -> 5), the next one is ignored.
    limited = EmpiricalNormalizer(1, until=4)
    limited.update(_col(1, 2, 3))
    limited.update(_col(4, 5))
    limited.update(_col(100, 100))
    assert limited.count.item() == 5 and limited.mean64.item() == pytest.approx(3.0)


def test_state_dict_restores_the_statistics() -> None:
    norm = EmpiricalNormalizer(2)
    norm.update(torch.tensor([[1.0, 10.0], [3.0, 30.0]]))
    state = norm.state_dict()
    assert {"mean", "std", "count"} <= set(state)
    fresh = EmpiricalNormalizer(2)
    fresh.load_state_dict(state)
    x = torch.tensor([[2.0, 20.0], [5.0, 0.0]])
    # mean (2, 20), std (1, 10): rows -> (0, 0) and (3 / 1.01, -20 / 10.01)
    expected = torch.tensor([[0.0, 0.0], [3.0 / 1.01, -20.0 / 10.01]])
    torch.testing.assert_close(fresh(x), expected)
    fresh.update(x)  # and it keeps accumulating from the restored count
    assert fresh.count.item() == 4


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="eps"):
        EmpiricalNormalizer(3, eps=0.0)
    with pytest.raises(ValueError, match="shape"):
        EmpiricalNormalizer(0)
    with pytest.raises(ValueError, match="shape"):
        EmpiricalNormalizer(3).update(torch.zeros(4, 2))
