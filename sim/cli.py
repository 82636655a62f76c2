"""``g1stack robot info|view|render``: the G1 model from the command line.

Module level stays light (no mujoco, no numpy-heavy work): ``robot info`` needs neither MuJoCo nor the assets,
and the render handler must choose ``$MUJOCO_GL`` before mujoco is imported.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys

from g1stack.cli_format import add_command, add_json_flag, add_model_options, add_variant_option, positive_int

DEFAULT_RENDER_PATH = "out/g1_default_pose.png"


def register(subparsers: argparse._SubParsersAction) -> None:
    from g1stack.contract.g1_constants import g1_variants

    variants = g1_variants()
    robot = add_command(
        subparsers,
        "robot",
        help="the G1 model: joint table, viewer, offscreen render",
        description="""
            The simulated G1: the official MJCF with g1stack's actuators (kp/kd from the motor armature),
            effort and soft limits, IMU and foot-contact sensors, a floor and the solver settings.

            examples:
              g1stack robot info                      # joint table: limits, gains, action scales, default pose
              g1stack robot info --json               # the same at full precision, for scripts
              g1stack robot render                    # PNG of the default pose (no display needed)
              g1stack robot view                      # interactive MuJoCo viewer (needs a display)
        """,
    )
    actions = robot.add_subparsers(dest="action", metavar="ACTION", required=True)

    info = add_command(
        actions,
        "info",
        help="joint table in SDK order: limits, gains, scales, default pose (no MuJoCo needed)",
        description="""
            Print the joints of a G1 variant in the canonical (SDK motor-slot) order with their hard and soft
            limits [rad], effort [N·m], velocity [rad/s], motor, armature [kg·m²], kp [N·m/rad],
            kd [N·m·s/rad], action scale [rad per unit action] and default pose [rad], plus the physics settings.
            The text table is rounded; --json prints every figure at full precision.

            examples:
              g1stack robot info
              g1stack robot info --variant g1_29dof_waist_locked
              g1stack robot info --json | python -c 'import json,sys; print(json.load(sys.stdin)["joints"][3])'
        """,
    )
    add_variant_option(info, variants)
    add_json_flag(info, "print JSON (full float precision) instead of a table")
    info.set_defaults(handler=_info)

    view = add_command(
        actions,
        "view",
        help="open the interactive MuJoCo viewer on the robot in its default pose (needs a display)",
        description="""
            Open MuJoCo's viewer on the G1 standing in its default pose, PD actuators holding it (the gains are
            the soft hardware gains, so without a policy the robot sags and falls after about a second; load
            the keyframe default_pose in the viewer's Simulation panel to start again). Needs a display
            ($DISPLAY or $WAYLAND_DISPLAY on Linux); without one, use `g1stack robot render`.

            examples:
              g1stack robot view
              g1stack robot view --mjcf ~/models/my_g1.xml
        """,
    )
    add_model_options(view, variants)
    view.set_defaults(handler=_view)

    render = add_command(
        actions,
        "render",
        help="write an offscreen PNG of the robot in its default pose (no display needed)",
        description="Render the G1 standing in its default pose, seen from its front-left, to a PNG file, without a\n"
        "display (MUJOCO_GL=egl, else osmesa, unless MUJOCO_GL is already set). Takes a few seconds on CPU.\n\n"
        "examples:\n"
        f"  g1stack robot render                          # writes {DEFAULT_RENDER_PATH}\n"
        "  g1stack robot render -o /tmp/g1.png --width 1280 --height 960\n"
        "  MUJOCO_GL=osmesa g1stack robot render        # force the software renderer",
    )
    render.add_argument("-o", "--output", default=DEFAULT_RENDER_PATH, help="PNG file to write (default: %(default)s)")
    render.add_argument("--width", type=positive_int, default=640, help="image width, pixels (default: %(default)s)")
    render.add_argument("--height", type=positive_int, default=480, help="image height, pixels (default: %(default)s)")
    add_model_options(render, variants)
    render.set_defaults(handler=_render)


# -- info ------------------------------------------------------------------------------------------------


def robot_info(variant: str) -> dict[str, object]:
    """Everything ``robot info`` shows, JSON-ready (joints in canonical order, full float precision)."""
    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.sim.physics import PhysicsSettings

    robot = g1_robot_spec(variant)
    return {
        "variant": robot.variant,
        "mode_machine": robot.mode_machine,
        "num_joints": robot.num_joints,
        "soft_limit_factor": robot.soft_limit_factor,
        "nominal_pelvis_height": robot.nominal_pelvis_height,
        "source": robot.source,
        "physics": PhysicsSettings().as_dict(),
        "joints": robot.table(),
    }


_COLUMNS: tuple[tuple[str, str, str], ...] = (
    # JSON key, header, format
    ("index", "idx", "{:>3d}"),
    ("sdk_index", "sdk", "{:>3d}"),
    ("name", "name", "{:<26s}"),
    ("lower", "lower", "{:>8.4f}"),
    ("upper", "upper", "{:>8.4f}"),
    ("soft_lower", "soft_lo", "{:>8.4f}"),
    ("soft_upper", "soft_hi", "{:>8.4f}"),
    ("effort", "effort", "{:>6.1f}"),
    ("velocity", "vel", "{:>5.1f}"),
    ("motor", "motor", "{:<7s}"),
    ("armature", "armature", "{:>9.6f}"),
    ("kp", "kp", "{:>7.3f}"),
    ("kd", "kd", "{:>6.3f}"),
    ("action_scale", "scale", "{:>6.4f}"),
    ("default_pos", "default", "{:>7.3f}"),
)


def format_info_table(info: dict) -> str:
    """The human-readable ``robot info`` text."""
    lines = [
        f"robot {info['variant']}  (mode_machine {info['mode_machine']}, {info['num_joints']} joints, SDK order)",
        f"source: {info['source']}",
        "",
    ]
    cells = [[fmt.format(row[key]) for key, _, fmt in _COLUMNS] for row in info["joints"]]
    widths = [max(len(c[i]) for c in cells) for i in range(len(_COLUMNS))]
    header = [h.ljust(w) if "<" in fmt else h.rjust(w) for (_, h, fmt), w in zip(_COLUMNS, widths, strict=True)]
    lines += ["  ".join(header).rstrip(), *("  ".join(c) for c in cells)]
    physics = info["physics"]
    lines += [
        "",
        "units: limits, default [rad]; effort [N·m]; vel [rad/s]; armature [kg·m²]; kp [N·m/rad]; kd [N·m·s/rad];",
        "       scale [rad per unit action]: target = default + scale · action; soft limits = "
        f"{info['soft_limit_factor']} × range about its centre",
        f"physics: dt {physics['timestep']} s, {physics['integrator']}, {physics['solver']} solver, "
        f"{physics['iterations']} iterations, {physics['ls_iterations']} line-search, {physics['cone']} cone",
        "(rounded for display; `g1stack robot info --json` gives full precision)",
    ]
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    info = robot_info(args.variant)
    print(json.dumps(info, indent=2, ensure_ascii=False) if args.json else format_info_table(info))
    return 0


# -- view ------------------------------------------------------------------------------------------------


def has_display() -> bool:
    """Whether a window can be opened: on Linux $DISPLAY or $WAYLAND_DISPLAY; macOS and Windows always."""
    if platform.system() != "Linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _view(args: argparse.Namespace) -> int:
    if not has_display():
        print(
            "g1stack: no display: `robot view` needs one ($DISPLAY or $WAYLAND_DISPLAY is not set).\n"
            "Run `g1stack robot render` for a PNG of the robot instead, or use ssh -X / a desktop session.",
            file=sys.stderr,
        )
        return 1
    import mujoco
    import mujoco.viewer

    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.sim.g1_model import DEFAULT_POSE_KEY, build_g1_model

    model = build_g1_model(g1_robot_spec(args.variant), args.mjcf)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(DEFAULT_POSE_KEY).id)
    mujoco.mj_forward(model, data)
    print(f"opening the MuJoCo viewer on {args.variant} (close the window to quit)")
    mujoco.viewer.launch(model, data)
    return 0


# -- render ----------------------------------------------------------------------------------------------


def _render(args: argparse.Namespace) -> int:
    from g1stack.sim.render import choose_gl_backend

    choose_gl_backend()  # before anything imports mujoco

    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.sim.render import render_default_pose

    path = render_default_pose(
        args.output, robot=g1_robot_spec(args.variant), mjcf=args.mjcf, width=args.width, height=args.height
    )
    print(path)
    return 0
