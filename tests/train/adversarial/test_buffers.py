"""The FIFO replay buffer, ADD's |Δ| normaliser and AMP's weighted motion transitions."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from g1stack.train.adversarial.dataset import ArrayTransitions, MotionTransitions
from g1stack.train.adversarial.diff_normalizer import DiffNormalizer
from g1stack.train.adversarial.replay import ReplayBuffer
from g1stack.train.env.rewards import TrackingState


def _rows(*values: float) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float32)[:, None]


def test_replay_buffer_is_fifo() -> None:
    buf = ReplayBuffer(4, 1)
    buf.add(_rows(0, 1, 2))
    assert len(buf) == 3
    assert buf.latest(2)[:, 0].tolist() == [1.0, 2.0]
    buf.add(_rows(3, 4, 5))  # 0 and 1, the oldest, are overwritten
    assert len(buf) == 4
    assert buf.latest(4)[:, 0].tolist() == [2.0, 3.0, 4.0, 5.0]  # oldest first
    assert buf.latest(10)[:, 0].tolist() == [2.0, 3.0, 4.0, 5.0]  # capped at len
    buf.add(_rows(10, 11, 12, 13, 14, 15))  # a batch larger than the buffer: only its last 4 stay
    assert buf.latest(4)[:, 0].tolist() == [12.0, 13.0, 14.0, 15.0]
    drawn = buf.sample(200, torch.Generator().manual_seed(0))[:, 0]
    assert set(drawn.tolist()) == {12.0, 13.0, 14.0, 15.0}  # uniform over what is stored, nothing else


def test_replay_buffer_checks_shapes_and_emptiness() -> None:
    buf = ReplayBuffer(3, 2)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    with pytest.raises(ValueError, match=r"\(M, 2\)"):
        buf.add(torch.zeros(4, 3))
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(0, 2)


def test_diff_normalizer_divides_by_the_running_mean_of_abs() -> None:
    norm = DiffNormalizer(2)
    x = torch.tensor([[4.0, 4.0]])
    assert norm(x).tolist() == [[4.0, 4.0]]  # identity before any data
    norm.update(torch.tensor([[1.0, -2.0], [3.0, 0.0]]))  # mean |x| = (2, 1)
    assert norm.mean_abs.tolist() == pytest.approx([2.0, 1.0])
    assert norm(x)[0].tolist() == pytest.approx([2.0, 4.0])
    norm.update(torch.tensor([[-6.0, 4.0]]))  # (2·2 + 6) / 3 = 10/3, (2·1 + 4) / 3 = 2
    assert norm.mean_abs.tolist() == pytest.approx([10.0 / 3.0, 2.0])
    assert norm.count.item() == 3
    # The zero vector stays the zero vector: no mean is subtracted.
    assert norm(torch.zeros(1, 2)).tolist() == [[0.0, 0.0]]


def test_diff_normalizer_floors_a_feature_that_is_always_zero() -> None:
    norm = DiffNormalizer(2, min_diff=1e-4)
    norm.update(torch.tensor([[0.5, 0.0], [-0.5, 0.0]]))
    # mean |x| = (0.5, 0): the second divisor is floored at 1e-4, so 2e-4 → 2 instead of a division by zero.
    assert norm(torch.tensor([[1.0, 2e-4]]))[0].tolist() == pytest.approx([2.0, 2.0])


class _FakeReference:
    """Two clips of 3 and 5 rows, weights 1 : 3. joint_pos[:, 0] of a row is its row number in the packed table,
    so Φ (joint angles first) tells which rows a transition took."""

    def __init__(self) -> None:
        self.num_ticks = np.array([3, 5])
        self.offsets = np.array([0, 3])
        self.num_clips = 2
        self.clips = (SimpleNamespace(name="a"), SimpleNamespace(name="b"))
        self.weights = np.array([0.25, 0.75])

    def state(self, clip_ids: np.ndarray, ticks: np.ndarray) -> TrackingState:
        rows = (self.offsets[clip_ids] + ticks).astype(np.float64)
        n = rows.size
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 2, 1))
        return TrackingState(
            joint_pos=rows[:, None],
            joint_vel=np.zeros((n, 1)),
            root_pos=np.zeros((n, 3)),
            root_quat=quat[:, 0],
            root_ang_vel=np.zeros((n, 3)),
            body_pos=np.zeros((n, 2, 3)),
            body_quat=quat,
            body_lin_vel=np.zeros((n, 2, 3)),
            body_ang_vel=np.zeros((n, 2, 3)),
            com_pos=np.zeros((n, 3)),
        )


def test_motion_transitions_pair_consecutive_rows_of_one_clip_drawn_by_weight() -> None:
    data = MotionTransitions(_FakeReference(), 0, np.array([1]), velocities=False)  # type: ignore[arg-type]
    assert data.feature_dim == 1 + 3  # one joint angle, one end-effector position
    assert data.table[:, 0].tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
    x = data.sample(4000, torch.Generator().manual_seed(0))
    first, second = x[:, 0], x[:, data.feature_dim]
    assert torch.equal(second, first + 1)  # (s, s') are rows k and k + 1
    # Starts: clip a rows 0–1 (row 2 is its last), clip b rows 3–6; never a pair across the clip boundary 2 → 3.
    assert set(first.tolist()) == {0.0, 1.0, 3.0, 4.0, 5.0, 6.0}
    share_a = (first < 3).float().mean().item()
    assert share_a == pytest.approx(0.25, abs=0.03)  # weight 1 : 3, whatever the clip lengths (σ ≈ 0.007)


def test_motion_transitions_refuse_single_frame_clips() -> None:
    ref = _FakeReference()
    ref.num_ticks = np.array([1, 5])
    with pytest.raises(ValueError, match="at least 2 frames"):
        MotionTransitions(ref, 0, np.array([1]))  # type: ignore[arg-type]


def test_array_transitions_sample_their_rows() -> None:
    data = ArrayTransitions(np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert data.feature_dim == 1
    assert {tuple(r) for r in data.sample(50, torch.Generator().manual_seed(1)).tolist()} == {(1.0, 2.0), (3.0, 4.0)}
