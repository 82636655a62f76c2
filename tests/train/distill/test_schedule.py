"""Distillation maths by hand: the two schedules' mixing probability and loss weights, J, the stepped action, and
PPO's weighted update (docs/train.md, "Teacher → student distillation")."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from g1stack.contract.errors import SpecError
from g1stack.train.distill.config import DistillConfig
from g1stack.train.distill.distiller import RNG_OFFSET, mix_actions
from g1stack.train.distill.schedule import (
    LossWeights,
    actor_steps_before,
    loss_weights,
    ppo_start_iteration,
    student_probability,
)
from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
from g1stack.train.ppo.ppo import PPO, PPOConfig, imitation_loss
from g1stack.train.ppo.storage import RolloutStorage

NOTES = DistillConfig(teachers=("t.onnx",), schedule="notes", beta=10.0)
INTERMIMIC = DistillConfig(teachers=("t.onnx",), schedule="intermimic")  # 50 / 550 / 500 / 100 / 700 / 400 / 0.1


# -- the notes' schedule ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("t", "p", "w"),
    [
        (0, 0.0, 0.0),  # t/β = 0: u ≤ 0 never (u ~ U[0, 1)), the teachers step; the loss is J alone
        (1, 0.1, 0.1),  # 1/10
        (4, 0.4, 0.4),  # 4/10
        (10, 1.0, 1.0),  # t = β: the student everywhere, PPO alone
        (25, 1.0, 1.0),  # min(2.5, 1)
    ],
)
def test_notes_schedule_by_hand(t: int, p: float, w: float) -> None:
    assert student_probability(NOTES, t) == pytest.approx(p)
    # loss = w·L_PPO + (1 − w)·J, the critic at full weight throughout (TD(λ) from the first iteration)
    assert loss_weights(NOTES, t, actor_step=123) == LossWeights(ppo=pytest.approx(w), imitation=pytest.approx(1 - w),
                                                                  value=1.0)  # fmt: skip


def test_notes_imitation_coef_scales_only_j() -> None:
    cfg = DistillConfig(teachers=("t.onnx",), beta=4.0, imitation_coef=2.0)
    # t = 1: w = 1/4, J's weight (1 − 1/4)·2 = 1.5
    assert loss_weights(cfg, 1).as_tuple() == pytest.approx((0.25, 1.5, 1.0))


# -- InterMimic's schedule (their epoch counts × 0.1) --------------------------------------------------------------


@pytest.mark.parametrize(
    ("t", "p_student"),
    [
        (0, 0.0),
        (50, 0.0),  # the teacher acts on every step until teacher_hold (their epoch 500)
        (100, 0.1),  # 1 − (1 − (100 − 50) / 500) = 0.1
        (300, 0.5),  # (300 − 50) / 500
        (550, 1.0),  # teacher_release (their 5500): the student alone
        (900, 1.0),
    ],
)
def test_intermimic_mixing_by_hand(t: int, p_student: float) -> None:
    assert student_probability(INTERMIMIC, t) == pytest.approx(p_student)


def test_intermimic_loss_phases_by_hand() -> None:
    cfg = INTERMIMIC
    # Before critic_start (their 5000): J alone, no critic, no PPO.
    assert loss_weights(cfg, 0).as_tuple() == (0.0, 1.0, 0.0)
    assert loss_weights(cfg, 499).as_tuple() == (0.0, 1.0, 0.0)
    # Critic warm-up: its weight ramps over critic_ramp = 100 iterations; J stays at 1.
    assert loss_weights(cfg, 500).as_tuple() == (0.0, 1.0, 0.0)
    assert loss_weights(cfg, 550).as_tuple() == pytest.approx((0.0, 1.0, 0.5))  # (550 − 500) / 100
    assert loss_weights(cfg, 650).as_tuple() == pytest.approx((0.0, 1.0, 1.0))  # min(1.5, 1)
    # From ppo_start = 700 the weights follow the actor step n: PPO min(n / 400, 1), J max(1 − n / 400, 0.1).
    assert ppo_start_iteration(cfg) == 700
    assert loss_weights(cfg, 700, actor_step=0).as_tuple() == pytest.approx((0.0, 1.0, 1.0))
    assert loss_weights(cfg, 705, actor_step=100).as_tuple() == pytest.approx((0.25, 0.75, 1.0))
    assert loss_weights(cfg, 715, actor_step=300).as_tuple() == pytest.approx((0.75, 0.25, 1.0))
    assert loss_weights(cfg, 718, actor_step=360).as_tuple() == pytest.approx((0.9, 0.1, 1.0))  # reaches the floor
    assert loss_weights(cfg, 800, actor_step=2000).as_tuple() == pytest.approx((1.0, 0.1, 1.0))  # floored at 0.1


def test_actor_steps_are_derived_from_the_iteration() -> None:
    # 5 epochs × 4 minibatches = 20 actor steps per update from iteration 700 on.
    assert actor_steps_before(INTERMIMIC, 699, 20) == 0
    assert actor_steps_before(INTERMIMIC, 700, 20) == 0
    assert actor_steps_before(INTERMIMIC, 703, 20) == 60
    # β = 400 actor steps = 20 iterations of 20 steps: PPO at full weight from iteration 720.
    assert loss_weights(INTERMIMIC, 720, actor_steps_before(INTERMIMIC, 720, 20)).ppo == 1.0


def test_config_refuses_bad_values() -> None:
    with pytest.raises(SpecError, match="schedule"):
        DistillConfig(schedule="dagger")
    with pytest.raises(SpecError, match="imitation_loss"):
        DistillConfig(imitation_loss="l1")
    with pytest.raises(SpecError, match="beta"):
        DistillConfig(beta=0.0)
    with pytest.raises(SpecError, match="teacher_hold"):
        DistillConfig(teacher_hold=600.0, teacher_release=550.0)
    with pytest.raises(SpecError, match="imitation_floor"):
        DistillConfig(imitation_floor=1.5)
    with pytest.raises(SpecError, match="teachers"):
        DistillConfig(teachers="one.onnx")  # type: ignore[arg-type]


# -- J --------------------------------------------------------------------------------------------------------------


def test_imitation_loss_against_a_hand_worked_pair() -> None:
    a_s = torch.tensor([[1.0, 2.0, 2.0], [0.0, 0.0, 0.0]])
    a_t = torch.tensor([[1.0, 0.0, 0.0], [3.0, 0.0, 4.0]])
    # Differences (0, 2, 2) and (−3, 0, −4): norms √8 = 2.828427 and 5; squared norms 8 and 25.
    assert imitation_loss(a_s, a_t, "l2").item() == pytest.approx((math.sqrt(8.0) + 5.0) / 2)  # 3.914214
    assert imitation_loss(a_s, a_t, "squared").item() == pytest.approx((8.0 + 25.0) / 2)  # 16.5
    # Equal actions: J = 0 and a zero (not NaN) gradient.
    x = torch.zeros(2, 3, requires_grad=True)
    imitation_loss(x, torch.zeros(2, 3)).backward()
    assert torch.equal(x.grad, torch.zeros(2, 3))


# -- which action is stepped ----------------------------------------------------------------------------------------


def test_the_stepped_action_follows_the_seeded_draws() -> None:
    student = torch.arange(12, dtype=torch.float32).reshape(6, 2)
    teacher = -student - 100.0
    # Seed 0: the distiller draws from default_rng(0 + 3): u = 0.0856, 0.2368, 0.8013, 0.5822, 0.0941, 0.4331.
    u = np.random.default_rng(0 + RNG_OFFSET).random(6)
    np.testing.assert_allclose(u, [0.08564917, 0.23681051, 0.80127447, 0.58216204, 0.09412864, 0.43312694], atol=1e-8)
    actions, stepped = mix_actions(student, teacher, u, 0.5)  # p = t/β = 5/10
    assert stepped.tolist() == [True, True, False, False, True, True]
    assert torch.equal(actions[stepped], student[stepped])
    assert torch.equal(actions[~stepped], teacher[~stepped])
    _, never = mix_actions(student, teacher, u, 0.0)  # t = 0: the teachers everywhere
    assert not never.any()
    _, always = mix_actions(student, teacher, u, 1.0)
    assert always.all()


# -- PPO's weighted update ------------------------------------------------------------------------------------------


def _filled_storage(policy: ActorCritic, teacher: torch.Tensor, stepped: torch.Tensor) -> RolloutStorage:
    t, n, d, a = 4, 3, 5, 2
    gen = torch.Generator().manual_seed(0)
    storage = RolloutStorage(t, n, d, d, a, distill=True)
    for _ in range(t):
        obs = torch.randn(n, d, generator=gen)
        actions, log_probs, means = policy.act(obs, gen)
        actions = torch.where(stepped[:, None], actions, teacher)
        log_probs = policy.log_prob(actions, means)
        storage.add(obs, obs, actions, log_probs, means, policy.value(obs).detach(), torch.randn(n, generator=gen),
                    torch.zeros(n, dtype=torch.bool), torch.zeros(n), teacher_actions=teacher,
                    student_mask=stepped)  # fmt: skip
    storage.compute_returns(torch.zeros(n), 0.99, 0.95, True)
    return storage


def test_update_with_j_alone_moves_the_actor_toward_the_teacher_and_leaves_the_critic() -> None:
    torch.manual_seed(0)
    cfg = PolicyConfig(actor_hidden=(16,), critic_hidden=(16,), normalize_obs=False)
    policy = ActorCritic(5, 5, 2, cfg)
    teacher = torch.tensor([[1.0, -1.0]] * 3)
    storage = _filled_storage(policy, teacher, torch.tensor([False, False, False]))
    critic_before = [p.detach().clone() for p in policy.critic.parameters()]
    obs = storage.obs.flatten(0, 1)
    j_before = imitation_loss(policy.action_mean(obs), teacher.repeat(4, 1)).item()
    ppo = PPO(policy, PPOConfig(num_learning_epochs=5, num_mini_batches=2, schedule="fixed", learning_rate=1e-2))
    calls: list[int] = []

    def weights(k: int) -> tuple[float, float, float]:
        calls.append(k)
        return 0.0, 1.0, 0.0  # InterMimic's first phase: J alone

    stats = ppo.update(storage, torch.Generator().manual_seed(1), loss_weights=weights)
    assert calls == list(range(10))  # one call per gradient step, numbered from 0
    assert all(torch.equal(a, b) for a, b in zip(critic_before, policy.critic.parameters(), strict=True))
    assert imitation_loss(policy.action_mean(obs), teacher.repeat(4, 1)).item() < j_before
    assert stats["student_frac"] == 0.0 and stats["surrogate_loss"] == 0.0  # no student sample: no PPO term
    assert stats["w_imitation"] == 1.0


def test_update_without_weights_refuses_nothing_and_with_weights_needs_teacher_actions() -> None:
    cfg = PolicyConfig(actor_hidden=(8,), critic_hidden=(8,))
    policy = ActorCritic(5, 5, 2, cfg)
    plain = RolloutStorage(2, 2, 5, 5, 2)
    with pytest.raises(ValueError, match="distill=True"):
        PPO(policy, PPOConfig()).update(plain, loss_weights=lambda k: (1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="exactly when"):
        plain.add(*(torch.zeros(2, 5),) * 2, torch.zeros(2, 2), torch.zeros(2), torch.zeros(2, 2), torch.zeros(2),
                  torch.zeros(2), torch.zeros(2, dtype=torch.bool), torch.zeros(2), teacher_actions=torch.zeros(2, 2),
                  student_mask=torch.zeros(2, dtype=torch.bool))  # fmt: skip


def test_the_ppo_term_averages_over_the_samples_the_student_stepped_only() -> None:
    torch.manual_seed(0)
    cfg = PolicyConfig(actor_hidden=(16,), critic_hidden=(16,), normalize_obs=False)
    policy = ActorCritic(5, 5, 2, cfg)
    stepped = torch.tensor([True, False, True])  # envs 0 and 2 stepped the student's action, env 1 the teacher's
    storage = _filled_storage(policy, torch.tensor([[0.5, 0.5]] * 3), stepped)
    ppo = PPO(policy, PPOConfig(num_learning_epochs=1, num_mini_batches=1, schedule="fixed"))
    stats = ppo.update(storage, torch.Generator().manual_seed(1), loss_weights=lambda k: (1.0, 0.0, 1.0))
    # One gradient step, taken at the behaviour policy: ratio = 1, so L_clip = −mean(A) over the student's samples
    # (8 of the 12: envs 0 and 2 at each of the 4 steps), the teacher's 4 left out.
    student_adv = storage.advantages[:, stepped]
    assert stats["surrogate_loss"] == pytest.approx(-student_adv.mean().item(), abs=1e-6)
    assert stats["student_frac"] == pytest.approx(8 / 12)
