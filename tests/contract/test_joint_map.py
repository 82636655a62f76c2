"""JointMap: name-based reordering between joint orders, with precise errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from g1stack.contract import G1_JOINT_NAMES_SDK_ORDER, JointMap, JointMapError


def test_permutation_moves_values_by_name() -> None:
    m = JointMap.between(["a", "b", "c"], ["c", "a", "b"])
    np.testing.assert_array_equal(m.index, [2, 0, 1])
    np.testing.assert_array_equal(m.apply(np.array([1.0, 2.0, 3.0])), [3.0, 1.0, 2.0])
    batch = np.array([[1, 2, 3], [10, 20, 30]])
    np.testing.assert_array_equal(m.apply(batch), [[3, 1, 2], [30, 10, 20]])
    assert not m.is_identity
    assert JointMap.between("abc", "abc").is_identity
    out = np.empty((2, 3), dtype=batch.dtype)
    assert m.apply(batch, out=out) is out


def test_missing_joints_need_a_fill_and_extra_ones_are_dropped_when_allowed() -> None:
    # Policy controls the legs only; the backend has an extra waist joint.
    m = JointMap.between(["knee", "hip"], ["hip", "waist", "knee"], allow_missing=True)
    assert m.missing == ("waist",)
    assert m.extra == ()
    np.testing.assert_array_equal(m.index, [1, -1, 0])
    np.testing.assert_array_equal(m.apply(np.array([0.6, -0.3]), fill=0.0), [-0.3, 0.0, 0.6])
    default_dst = np.array([9.0, 0.25, 9.0])  # only the missing joint's entry is used
    np.testing.assert_array_equal(m.apply(np.array([[0.6, -0.3]]), fill=default_dst), [[-0.3, 0.25, 0.6]])
    with pytest.raises(JointMapError, match=r"joints \['waist'\] are missing from the source; pass fill="):
        m.apply(np.array([0.6, -0.3]))
    with pytest.raises(JointMapError, match=r"fill has shape \(2,\)"):
        m.apply(np.array([0.6, -0.3]), fill=np.zeros(2))
    back = JointMap.between(["hip", "waist", "knee"], ["knee", "hip"], allow_extra=True)
    assert back.extra == ("waist",)
    np.testing.assert_array_equal(back.apply(np.array([1.0, 2.0, 3.0])), [3.0, 1.0])


def test_errors_list_every_problem_by_name() -> None:
    with pytest.raises(JointMapError, match=r"duplicate joint names in the source: \['a'\]"):
        JointMap.between(["a", "b", "a"], ["a", "b"])
    with pytest.raises(JointMapError, match=r"duplicate joint names in the destination: \['b'\]"):
        JointMap.between(["a", "b"], ["b", "b"])
    with pytest.raises(JointMapError) as info:
        JointMap.between(["a", "b", "x"], ["a", "b", "y", "z"])
    assert "destination joints missing from the source: ['y', 'z']" in str(info.value)
    assert "source joints not in the destination: ['x']" in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(JointMapError, match="the last axis must hold the 2 source joints"):
        JointMap.between(["a", "b"], ["b", "a"]).apply(np.zeros((4, 3)))
    with pytest.raises(JointMapError, match="non-empty strings"):
        JointMap.between(["a", ""], ["a"])


@given(st.permutations(G1_JOINT_NAMES_SDK_ORDER), st.integers(1, 8))
def test_a_to_b_to_a_is_the_identity_for_permutations(order: list[str], num_envs: int) -> None:
    values = np.arange(num_envs * 29, dtype=np.float64).reshape(num_envs, 29)
    a_to_b = JointMap.between(G1_JOINT_NAMES_SDK_ORDER, order)
    b_to_a = JointMap.between(order, G1_JOINT_NAMES_SDK_ORDER)
    in_b = a_to_b.apply(values)
    # Each value lands at its joint's position in the new order.
    for k in (0, 13, 28):
        assert in_b[0, order.index(G1_JOINT_NAMES_SDK_ORDER[k])] == values[0, k]
    np.testing.assert_array_equal(b_to_a.apply(in_b), values)
    np.testing.assert_array_equal(a_to_b.inverse().apply(in_b), values)
