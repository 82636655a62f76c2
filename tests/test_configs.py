"""Files in configs/ load through their typed dataclass without error."""

from __future__ import annotations

from pathlib import Path

from g1stack.user_config import UserConfig, load_user_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_user_config_example_loads_and_documents_every_setting() -> None:
    example = CONFIGS / "user" / "config.example.yaml"
    assert load_user_config(example) == UserConfig()  # every line is a commented-out example
    text = example.read_text()
    for name in UserConfig.__dataclass_fields__:
        assert f"# {name}:" in text, f"the example does not show {name}"
