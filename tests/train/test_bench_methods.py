"""``bench methods`` helpers: the discriminator's start/end figures, the Markdown table, argument checks."""

from __future__ import annotations

import pytest

from g1stack.contract.errors import G1StackError
from g1stack.train.bench_methods import discriminator_figures, run, table


def test_discriminator_figures_average_the_first_and_last_window() -> None:
    rows = [{"iteration": i, "disc/reward": 0.1 * i, "disc/d_data": 1.0} for i in range(1, 7)]
    figures = discriminator_figures(rows, window=2)
    assert figures is not None
    assert figures["disc/reward"]["first"] == pytest.approx(0.15)  # (0.1 + 0.2) / 2
    assert figures["disc/reward"]["last"] == pytest.approx(0.55)  # (0.5 + 0.6) / 2
    assert figures["disc/d_data"] == {"first": 1.0, "last": 1.0}
    assert figures["disc/grad_penalty"] == {"first": None, "last": None}  # never logged
    assert discriminator_figures([{"iteration": 1, "mean_reward": 0.3}]) is None  # DeepMimic: no discriminator


def test_table_has_one_row_per_method_in_cm_and_millions_of_steps() -> None:
    final = {"success_rate": 0.9375, "fall_rate": 0.0625, "body_pos_error_m": 0.0312, "root_pos_error_m": 0.025,
             "joint_error_rad": 0.0471}  # fmt: skip
    disc = {"disc/d_data": {"first": 0.04, "last": 0.71}, "disc/d_policy": {"first": -0.43, "last": -0.93},
            "disc/reward": {"first": 0.456, "last": 0.152}}  # fmt: skip
    report = {
        "methods": {
            "deepmimic": {"final": final, "criterion": {"reached": True, "env_steps": 1_382_400}},
            "amp": {"final": final, "criterion": {"reached": False, "env_steps": None}, "discriminator": disc},
        }
    }
    lines = table(report).splitlines()
    assert len(lines) == 4
    assert lines[2] == "| deepmimic | 0.94 | 0.06 | 3.1 | 2.5 | 0.047 | 1.38 M | – | – |"
    assert lines[3].endswith("| not reached | 0.04 / -0.43 → 0.71 / -0.93 | 0.46 → 0.15 |")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"methods": ("deepmimic", "gail")}, "gail"), ({"methods": ()}, "unknown"), ({"iterations": 0}, "at least 1")],
)
def test_bad_arguments_are_refused_before_any_training(kwargs, message, tmp_path) -> None:
    with pytest.raises(G1StackError, match=message):
        run(out_dir=tmp_path, **kwargs)
    assert not any(tmp_path.iterdir())
