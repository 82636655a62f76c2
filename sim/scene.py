"""The floor scene the G1 stands in: a checkered ground plane named ``floor``, a skybox and two lights.

The official MJCF is the robot alone; this adds what a simulation and a rendered picture need. The floor is an
infinite plane at z = 0 that collides with everything (contype/conaffinity 1, MuJoCo's default friction).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import mujoco

FLOOR_GEOM = "floor"
"""Name of the ground plane geom (z = 0)."""

OFFSCREEN_SIZE = (1280, 960)
"""Offscreen framebuffer (width, height), pixels: the largest image ``g1stack robot render`` can make without
enlarging it (the renderer enlarges it on demand)."""


def add_floor_scene(spec: mujoco.MjSpec) -> None:
    """Add the floor, skybox, lights and visual defaults to ``spec`` (in place)."""
    import mujoco

    spec.add_texture(
        name="skybox",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.3, 0.5, 0.7],
        rgb2=[0.0, 0.0, 0.0],
        width=512,
        height=3072,
    )
    spec.add_texture(
        name="floor_checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        mark=mujoco.mjtMark.mjMARK_EDGE,
        rgb1=[0.2, 0.3, 0.4],
        rgb2=[0.1, 0.2, 0.3],
        markrgb=[0.8, 0.8, 0.8],
        width=300,
        height=300,
    )
    material = spec.add_material(name="floor", texrepeat=[5.0, 5.0], texuniform=True, reflectance=0.1)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"

    spec.worldbody.add_geom(
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],  # 0 half-sizes: infinite plane; 0.05 m grid spacing for rendering
        material="floor",
        contype=1,
        conaffinity=1,
    )
    # Fill light: even light on the floor everywhere, no shadow (a directional light's shadow map covering the
    # whole plane is too coarse and speckles the floor).
    spec.worldbody.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, 3.0],
        dir=[-0.3, 0.3, -1.0],
        diffuse=[0.4, 0.4, 0.4],
        specular=[0.1, 0.1, 0.1],
        castshadow=False,
    )
    # Key light: a spot that follows the robot's centre of mass and casts its shadow.
    spec.worldbody.add_light(
        name="key",
        type=mujoco.mjtLightType.mjLIGHT_SPOT,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=[1.0, -1.0, 4.0],  # m, offset kept from the robot's centre of mass
        dir=[-1.0, 1.0, -4.0],
        cutoff=35.0,  # deg
        diffuse=[0.5, 0.5, 0.5],
        specular=[0.2, 0.2, 0.2],
        castshadow=True,
    )

    visual = spec.visual
    visual.headlight.diffuse = [0.6, 0.6, 0.6]
    visual.headlight.ambient = [0.3, 0.3, 0.3]
    visual.headlight.specular = [0.0, 0.0, 0.0]
    visual.rgba.haze = [0.15, 0.25, 0.35, 1.0]
    visual.global_.azimuth = -135.0  # viewer camera looks along -x-y: placed front-left of the robot, deg
    visual.global_.elevation = -15.0
    visual.global_.offwidth, visual.global_.offheight = OFFSCREEN_SIZE
