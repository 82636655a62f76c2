"""What the daemon drives, built from its config: the backend (a profile's, or a simulated pair's) and the policy.

Both are built before anything moves (the start-up order: ``lifecycle``): the backend is built, not configured, so
that its joints and inputs are known; the policy is loaded and checked against them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy.config import DeployConfig
from g1stack.deploy.daemon.errors import DaemonError
from g1stack.deploy.daemon.standing import DEFAULT_CONTROL_DT, write_standing_policy
from g1stack.hw_drivers.base import HardwareBackend
from g1stack.yaml_io import read_yaml

if TYPE_CHECKING:
    from g1stack.deploy.policy_runtime import PolicyRuntime
    from g1stack.hw_drivers.simulated.pair import SimPair


def build_backend(config: DeployConfig) -> tuple[HardwareBackend, SimPair | None]:
    """The backend ``config.hardware`` names, built (not configured), and the simulated pair it belongs to (None for
    a profile's backend)."""
    hw = config.hardware
    from g1stack.hw_drivers import registry
    from g1stack.hw_drivers.profile import load_profile

    if hw.simulated is not None:
        pair = registry.simulated_pair(hw.simulated, **hw.simulated_options)
        return pair.backend, pair
    if isinstance(hw.profile, dict):
        raw, base = dict(hw.profile), Path(config.base_dir)
    else:
        assert hw.profile is not None  # HardwareConfig: exactly one of profile and simulated
        path = config.resolve(hw.profile)
        raw, base = read_yaml(path, error=DaemonError, what="hardware profile"), path.parent
    if hw.options:
        raw["options"] = {**(raw.get("options") or {}), **hw.options}
    profile = load_profile(raw, base_dir=base)
    return registry.open_backend(profile), None


def load_policy(
    config: DeployConfig, robot: RobotSpec, backend: HardwareBackend, session_dir: Path
) -> PolicyRuntime | None:
    """The policy ``config.policy`` names, loaded and checked against ``backend`` (None: the config names none).

    The builtin standing policy is written into ``session_dir`` first (``standing_policy.onnx``).
    """
    from g1stack.deploy.policy_runtime import PolicyRuntime

    pc, loop = config.policy, config.loop
    if pc.builtin is not None:
        dt = loop.control_dt if loop.control_dt is not None else DEFAULT_CONTROL_DT
        path = write_standing_policy(
            robot, session_dir / "standing_policy.onnx", gains=pc.builtin_gains,
            stand=config.stand, gain=pc.builtin_gain, control_dt=dt,
        )  # fmt: skip
    elif pc.path is not None:
        path = config.resolve(pc.path)
    else:
        return None
    return PolicyRuntime.load(
        path,
        backend_joint_names=backend.joint_names,
        backend_provides=backend.provides,
        robot=robot,
        control_dt=loop.control_dt,
        motion_dir=config.resolve(pc.motion_dir) if pc.motion_dir else None,
        max_bytes=pc.max_bytes,
        expected_sha256=pc.sha256 if pc.builtin is None else None,
    )


def timing_text(figures: dict[str, float]) -> str:
    """Admission timing figures (``admission.check_inference_time``) as one log line: ``name value, …``."""
    return ", ".join(f"{k} {v:.3g}" for k, v in figures.items())
