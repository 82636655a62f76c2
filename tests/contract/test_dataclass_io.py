"""contract.dataclass_io: the one strict dataclass-from-mapping reader that training, hardware and deploy use."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from g1stack.contract.dataclass_io import from_mapping, to_plain


class Misfit(ValueError):  # a ValueError, like ConfigError: the pass-through branch is what is tested
    pass


@dataclass(frozen=True)
class Span:
    low: float = 0.0
    high: float = 1.0

    def __post_init__(self) -> None:
        if self.low > self.high:
            raise ValueError(f"low {self.low} > high {self.high}")


@dataclass(frozen=True)
class Settings:
    name: str
    rate_hz: int = 500
    gain: float = 1.0
    enabled: bool = True
    span: Span = field(default_factory=Span)
    hidden: tuple[int, ...] = (64, 64)
    pair: tuple[float, str] = (0.5, "a")
    tags: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    limit: float | None = None


def read(data: object, *, lenient: bool = False) -> Settings:
    return from_mapping(Settings, data, "cfg.yaml", error=Misfit, lenient=lenient)


def test_a_full_mapping_round_trips_through_to_plain() -> None:
    cfg = read({"name": "x", "rate_hz": 250, "gain": 2, "span": [0.1, 0.9], "hidden": [8], "pair": [1, "b"],
                "tags": ["t"], "extra": {"k": 1}, "limit": None})  # fmt: skip
    assert cfg == Settings("x", 250, 2.0, True, Span(0.1, 0.9), (8,), (1.0, "b"), ["t"], {"k": 1}, None)
    assert isinstance(cfg.gain, float) and isinstance(cfg.hidden, tuple)  # an int 2 is read as the number 2.0
    plain = to_plain(cfg)
    assert plain["span"] == {"low": 0.1, "high": 0.9} and plain["hidden"] == [8] and plain["pair"] == [1.0, "b"]
    assert read(plain) == cfg


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2], r"^cfg\.yaml: expected a mapping for Settings, got list$"),
        ({"name": "x", "rat_hz": 1}, r"^cfg\.yaml: unknown key\(s\) \['rat_hz'\]; known: \['enabled', "),
        ({"gain": 1.0}, r"^cfg\.yaml: missing key 'name'$"),
        ({"name": "x", "rate_hz": True}, r"^cfg\.yaml\.rate_hz: expected an integer, got True$"),
        ({"name": "x", "rate_hz": 2.5}, r"^cfg\.yaml\.rate_hz: expected an integer, got 2\.5$"),
        ({"name": "x", "gain": False}, r"^cfg\.yaml\.gain: expected a number, got False$"),
        ({"name": "x", "gain": "3e-4"}, r"^cfg\.yaml\.gain: expected a number, got '3e-4'$"),  # strict
        ({"name": "x", "enabled": "yes"}, r"^cfg\.yaml\.enabled: expected true or false, got 'yes'$"),
        ({"name": 3}, r"^cfg\.yaml\.name: expected a string, got 3$"),
        ({"name": "x", "gain": None}, r"^cfg\.yaml\.gain: may not be null$"),
        ({"name": "x", "hidden": 8}, r"^cfg\.yaml\.hidden: expected a list, got 8$"),  # strict
        ({"name": "x", "hidden": [8, "w"]}, r"^cfg\.yaml\.hidden\[1\]: expected an integer, got 'w'$"),
        ({"name": "x", "pair": [1.0]}, r"^cfg\.yaml\.pair: expected 2 values, got 1$"),
        ({"name": "x", "extra": [1]}, r"^cfg\.yaml\.extra: expected a mapping, got \[1\]$"),
        ({"name": "x", "span": {"lo": 0}}, r"^cfg\.yaml\.span: unknown key\(s\) \['lo'\]"),
        ({"name": "x", "span": [0.9, 0.1]}, r"^cfg\.yaml\.span: low 0\.9 > high 0\.1$"),  # the dataclass's own check
    ],
)
def test_every_misfit_names_its_key_path(data: object, message: str) -> None:
    with pytest.raises(Misfit, match=message):
        read(data)


def test_lenient_reads_a_single_value_as_a_tuple_and_a_numeric_string_as_a_number() -> None:
    cfg = read({"name": "x", "hidden": 8, "gain": "3e-4"}, lenient=True)
    assert cfg.hidden == (8,) and cfg.gain == pytest.approx(3e-4)
    with pytest.raises(Misfit, match=r"^cfg\.yaml\.gain: expected a number, got 'fast'$"):
        read({"name": "x", "gain": "fast"}, lenient=True)


def test_an_error_of_the_callers_type_from_validation_passes_through_unwrapped() -> None:
    @dataclass(frozen=True)
    class Checked:
        value: int = 0

        def __post_init__(self) -> None:
            if self.value < 0:
                raise Misfit("value: must be >= 0")

    with pytest.raises(Misfit, match=r"^value: must be >= 0$"):  # no second "where" prefix
        from_mapping(Checked, {"value": -1}, "cfg.yaml", error=Misfit)
