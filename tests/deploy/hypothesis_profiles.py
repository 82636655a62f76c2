"""Hypothesis profiles of the deploy property tests (imported by the modules that have properties).

``G1STACK_HYPOTHESIS_PROFILE=long`` runs every deploy property with at least 10 000 examples (``make test-long``);
the default keeps each test's own count. Show the counts with ``--hypothesis-show-statistics``.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

LONG_EXAMPLES = 10_000
settings.register_profile("default", settings.get_profile("default"))
settings.register_profile(
    "long", max_examples=LONG_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("G1STACK_HYPOTHESIS_PROFILE", "default"))


def examples(count: int) -> int:
    """A property's example count: its own ``count``, or the long profile's when that is larger."""
    return max(count, settings.default.max_examples if settings.default is not None else count)
