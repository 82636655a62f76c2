"""RolloutStorage: minibatches cover every sample once per epoch with aligned fields; fill/GAE guards."""

from __future__ import annotations

import pytest
import torch

from g1stack.train.ppo.gae import compute_gae
from g1stack.train.ppo.storage import RolloutStorage

T, N = 4, 3  # 12 samples


def _filled() -> RolloutStorage:
    """Every field of sample (t, n) encodes its id k = t·N + n, so misaligned rows would show."""
    storage = RolloutStorage(T, N, obs_dim=2, critic_obs_dim=1, num_actions=1)
    for t in range(T):
        k = torch.arange(N, dtype=torch.float32) + t * N
        storage.add(
            obs=torch.stack([k, -k], dim=1),
            critic_obs=k[:, None],
            actions=(k + 0.5)[:, None],
            log_probs=-k,
            means=(k + 0.25)[:, None],
            values=k / 10,
            rewards=torch.ones(N),
            dones=torch.zeros(N, dtype=torch.bool),
            bootstrap=torch.zeros(N),
        )
    return storage


def test_each_epoch_covers_every_sample_once_with_aligned_fields() -> None:
    storage = _filled()
    storage.compute_returns(torch.zeros(N), 0.9, 0.9, normalize_advantage=False)
    batches = list(storage.minibatches(num_mini_batches=5, num_epochs=2, generator=torch.Generator().manual_seed(0)))
    assert len(batches) == 10
    # 12 samples in 5 minibatches: sizes 3, 3, 2, 2, 2
    assert [len(b.obs) for b in batches[:5]] == [3, 3, 2, 2, 2]
    epochs = []
    for epoch in (batches[:5], batches[5:]):
        ids = torch.cat([b.obs[:, 0] for b in epoch])
        assert sorted(ids.tolist()) == list(range(12))
        epochs.append(ids.tolist())
        for b in epoch:
            k = b.obs[:, 0]
            torch.testing.assert_close(b.obs[:, 1], -k)
            torch.testing.assert_close(b.critic_obs[:, 0], k)
            torch.testing.assert_close(b.actions[:, 0], k + 0.5)
            torch.testing.assert_close(b.old_log_probs, -k)
            torch.testing.assert_close(b.old_means[:, 0], k + 0.25)
            torch.testing.assert_close(b.old_values, k / 10)
            t, n = (k // N).long(), (k % N).long()
            torch.testing.assert_close(b.returns, storage.returns[t, n])
            torch.testing.assert_close(b.advantages, storage.advantages[t, n])
    assert epochs[0] != epochs[1]  # reshuffled per epoch
    again = storage.minibatches(5, 2, torch.Generator().manual_seed(0))
    assert torch.cat([b.obs[:, 0] for b in again]).tolist() == epochs[0] + epochs[1]  # seeded: reproducible


def test_compute_returns_normalises_advantages_but_not_returns() -> None:
    storage = _filled()
    storage.compute_returns(torch.full((N,), 2.0), 0.9, 0.8, normalize_advantage=True)
    adv, ret = compute_gae(storage.rewards, storage.values, storage.dones, None, torch.full((N,), 2.0), 0.9, 0.8)
    torch.testing.assert_close(storage.returns, ret)  # from the raw advantages
    torch.testing.assert_close(storage.advantages, (adv - adv.mean()) / (adv.std() + 1e-8))
    assert storage.advantages.mean().item() == pytest.approx(0.0, abs=1e-6)
    assert storage.advantages.std().item() == pytest.approx(1.0, abs=1e-5)


def test_guards() -> None:
    storage = _filled()
    with pytest.raises(RuntimeError, match="full"):
        zeros = torch.zeros(N)
        storage.add(
            torch.zeros(N, 2), zeros[:, None], zeros[:, None], zeros, zeros[:, None], zeros, zeros, zeros.bool(), zeros
        )
    with pytest.raises(ValueError, match="num_mini_batches"):
        next(storage.minibatches(13, 1))
    storage.clear()
    assert storage.step == 0
    with pytest.raises(RuntimeError, match="fill it"):
        storage.compute_returns(torch.zeros(N), 0.9, 0.9, normalize_advantage=False)
