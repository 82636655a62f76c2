"""The unitree_dds simulated pair: a UnitreeDdsBackend and a started peer process on a test-unique loopback domain."""

from __future__ import annotations

from typing import Any

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.hw_drivers.base import BackendTiming
from g1stack.hw_drivers.simulated.dds_g1.constants import SIM_TIMING
from g1stack.hw_drivers.simulated.dds_g1.device import DdsG1Device
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError, JointLimits


def simulated_pair(
    *,
    joint_names: tuple[str, ...] | None = None,
    seed: int = 0,
    plant: Any = None,
    domain_id: int | None = None,
    variant: str = "g1_29dof",
    peer_mode_machine: int | None = None,
    rate_hz: float = 500.0,
    lease_s: float | None = 1.0,
    timing: BackendTiming | None = None,
    backend_options: dict[str, Any] | None = None,
    startup_timeout_s: float = 30.0,
    hold: str = "fixed",
    wait_for_lowcmd: bool = False,
) -> SimPair:
    """A UnitreeDdsBackend (built, not configured) and a started peer process on a test-unique loopback domain.

    ``plant``: None or ``"auto"`` (the MuJoCo G1 if available), ``"mujoco"``, ``"joint_space"`` — a name, because
    the plant lives in the peer process (a Plant object cannot be handed over). ``peer_mode_machine``: what the peer
    reports (default: the variant's). ``hold``: ``fixed`` (on a stand), ``band`` or ``none`` (free standing:
    the MuJoCo G1 only); ``wait_for_lowcmd``: the physics starts with the first LowCmd_ (a free robot is still
    standing when the backend takes over). ``backend_options``: UnitreeDdsConfig fields to override. The pair runs in
    real time (``lock_step=False``: ``advance`` sleeps); ``pair.plant`` is a read-only view of the peer's plant.
    """
    from g1stack.hw_drivers.backends.unitree_dds import UnitreeDdsBackend, UnitreeDdsConfig
    from g1stack.hw_drivers.dds.participant import unique_domain_id

    if plant is not None and not isinstance(plant, str):
        raise HardwareError("unitree_dds simulated_pair: the plant runs in the peer process; pass plant as a name "
                            "('auto', 'mujoco', 'joint_space'), not a Plant object")  # fmt: skip
    try:
        robot = g1_robot_spec(variant)
    except ValueError as exc:
        raise HardwareError(f"unitree_dds simulated_pair: {exc}") from None
    names = tuple(joint_names) if joint_names else robot.joint_names
    domain = unique_domain_id() if domain_id is None else domain_id
    options = {"interface": "lo", "domain_id": domain, "variant": variant, "lease_s": lease_s,
               "state_timeout_s": 5.0, **(backend_options or {})}  # fmt: skip
    backend = UnitreeDdsBackend(
        JointLimits.from_robot_spec(robot, names), UnitreeDdsConfig(**options), timing=timing or SIM_TIMING
    )
    device = DdsG1Device(names, domain_id=domain, variant=variant, mode_machine=peer_mode_machine,
                         plant=plant or "auto", rate_hz=rate_hz, seed=seed, lease_s=lease_s,
                         startup_timeout_s=startup_timeout_s, hold=hold,
                         wait_for_lowcmd=wait_for_lowcmd)  # fmt: skip
    device.start()
    # state.q is the newest LowState_ (≤ one read timeout old) while the plant view is read a pipe round trip later:
    # in real time they differ by the joint's motion in between, float32 quantisation aside.
    notes = {"domain_id": domain, "plant": device.info.get("plant"), "q_tolerance": 5e-3, "real_time": True}
    return SimPair(backend=backend, device=device, plant=device.plant, lock_step=False, settle_s=0.0, notes=notes)
