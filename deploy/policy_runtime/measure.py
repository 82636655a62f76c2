"""Benchmark of the tick: per-tick compute of runtime + safety against a bare ``session.run`` of the same model.

Offline only, on a fixed state; never on the robot's tick (``deploy.bench`` has the full ``g1stack bench`` report).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from g1stack.contract.timing_stats import median_p99
from g1stack.deploy.policy_runtime.runtime import PolicyRuntime
from g1stack.hw_drivers.types import JointCommand, RobotState

if TYPE_CHECKING:
    from g1stack.deploy.safety import SafetyLayer


def _stats(prefix: str, ns: np.ndarray) -> dict[str, float]:
    return median_p99(ns, "us", prefix=f"{prefix}_")


def measure_tick(
    runtime: PolicyRuntime,
    safety: SafetyLayer,
    state: RobotState,
    n: int = 2000,
    *,
    encode: Callable[[JointCommand], object] | None = None,
    warmup: int = 200,
) -> dict[str, float]:
    """Per-tick compute of runtime + safety on a fixed state, against a bare ``session.run`` of the same model.

    One tick = ``runtime.step`` + ``safety.check`` + ``safety.filter`` (+ ``encode(cmd)`` if given, e.g. a backend
    codec). The state is copied and its ``seq``/``timestamp`` advanced every tick so staleness never trips. Returns
    median and p99 (µs) of: obs, inference, decode_safety (decode + check + filter + encode), tick, bare_run
    (``session.run`` allocating its output, the plain onnxruntime call) and bare_iobinding (the same bound call the
    runtime makes, without anything around it); ``ratio_median`` / ``ratio_p99`` = tick / bare_run and
    ``ratio_median_iobinding`` = tick / bare_iobinding.
    """
    state = state.copy()
    runtime.reset(state)
    safety.reset(state)
    obs_ns, inf_ns, rest_ns, tick_ns = (np.empty(n, dtype=np.int64) for _ in range(4))
    clock = time.perf_counter_ns
    for i in range(warmup + n):
        state.seq += 1
        state.timestamp = time.monotonic()
        t0 = clock()
        cmd = runtime.step(state)
        t1 = clock()
        verdict = safety.check(state, runtime.obs, runtime.raw_action, now=state.timestamp)
        out = safety.filter(cmd, state) if verdict.ok else safety.damping_command()
        if encode is not None:
            encode(out)
        t2 = clock()
        if i >= warmup:
            k = i - warmup
            tick_ns[k] = t2 - t0
            obs_ns[k] = int(runtime.timings.obs_s * 1e9)
            inf_ns[k] = int(runtime.timings.inference_s * 1e9)
            rest_ns[k] = (t2 - t1) + int(runtime.timings.decode_s * 1e9)
    obs = runtime.obs.copy()
    feed = {runtime.spec.onnx_input_name: obs}
    fetch = [runtime.spec.onnx_output_name]
    bare_ns, bound_ns = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for samples, call in ((bare_ns, lambda: runtime.session.run(fetch, feed)), (bound_ns, runtime._session_run)):
        for _ in range(warmup):
            call()
        for k in range(n):
            t0 = clock()
            call()
            samples[k] = clock() - t0
    result: dict[str, float] = {"n": float(n)}
    for prefix, samples in (
        ("obs", obs_ns),
        ("inference", inf_ns),
        ("decode_safety", rest_ns),
        ("tick", tick_ns),
        ("bare_run", bare_ns),
        ("bare_iobinding", bound_ns),
    ):
        result.update(_stats(prefix, samples))
    result["ratio_median"] = result["tick_median_us"] / result["bare_run_median_us"]
    result["ratio_p99"] = result["tick_p99_us"] / result["bare_run_p99_us"]
    result["ratio_median_iobinding"] = result["tick_median_us"] / result["bare_iobinding_median_us"]
    return result
