"""MJCF builder for the xArm tabletop scenes (robot and human-hand variants).

The scene is written as a string so that visual variants (goal shape and colour, table colour,
light, skin tone) are plain parameters. Geometry follows the reference (GraphIRL's xArm scenes,
spec §6.1/§6.2) where it matters for the task: the table, the workspace, the mocap-driven end
effector with its fixed downward orientation, the tool-centre point and the two cameras. The arm
itself is built from the xArm7's published kinematics (``xarm7_kinematics.md``) with simple geoms
(capsules, cylinders, boxes) instead of the meshes.

Frames used below:

* world: x from the robot towards the third-person camera, z up; the table top is at z = 0.58.
* gripper: the frame of the xArm gripper base when the end effector points down (mocap quaternion
  ``[0, 1, 0, 0]``): x = -world x, y = world y, z = -world z. The tool-centre point (site
  ``grasp``) is 0.172 along its z, i.e. 0.172 below the gripper base.

The human-hand scene has no robot: a mocap body ``hand`` whose frame is the gripper frame put at
the palm centre (site ``palm``), so the egocentric camera sits at the same place relative to the
effector point in both scenes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

# --- scene constants (reference values, spec §6.1-§6.3) ------------------------------------------

TABLE_POS = (1.555, 0.3, 0.53625)
TABLE_HALF = (0.3, 0.6, 0.04375)
TABLE_TOP_Z = TABLE_POS[2] + TABLE_HALF[2]  # 0.58
CENTER_OF_TABLE = (1.655, 0.3, 0.53625)
TIMESTEP = 0.002
N_SUBSTEPS = 20
CONTROL_DT = TIMESTEP * N_SUBSTEPS  # 0.04 s, 25 Hz
GRASP_OFFSET = 0.172
"""Tool-centre point below the gripper base (metres)."""
EE_QUAT = (0.0, 1.0, 0.0, 0.0)
"""Fixed orientation of the mocap / link7 (w, x, y, z): 180 degrees about x, gripper down."""
GRIPPER_QUAT = (0.0, 0.0, 1.0, 0.0)
"""The resulting gripper-base orientation in the world (link7 * (0, 0, 0, 1))."""
GOAL_RADIUS = 0.0475
GOAL_HALF_HEIGHT = 0.0015
ROBOT_MOUNT = (1.02, 0.3, 0.50)
"""Where the arm's mounting flange sits (a pedestal beside the table).

Chosen so that the end effector reaches x in [1.2, 1.7], y in [0.1, 0.5] at the task height with
the gripper pointing down and no joint near a limit (checked in the tests).
"""

THIRD_PERSON = {"pos": (2.10, 0.3, 1.4), "euler": (0.0, 0.83, 1.57), "fovy": 50.0}
FIRST_PERSON = {"pos": (0.15, -0.05, -0.25), "euler": (math.pi, 0.2, -math.pi / 2), "fovy": 25.0}
"""Egocentric camera, in the gripper frame."""

# xArm7 kinematic chain: (body, parent, pos, quat (w, x, y, z) or None, joint, range or None, mass).
# From xarm7_kinematics.md; ranges of +-2 pi are written as unlimited joints.
XARM7_CHAIN: tuple[tuple[str, str, tuple[float, float, float], tuple[float, ...] | None, str | None,
                         tuple[float, float] | None, float], ...] = (
    ("link_base", "world", (0.0, 0.0, 0.12), None, None, None, 0.886),
    ("link1", "link_base", (0.0, 0.0, 0.267), None, "joint1", None, 2.382),
    ("link2", "link1", (0.0, 0.0, 0.0), (1, -1, 0, 0), "joint2", (-2.059, 2.0944), 1.869),
    ("link3", "link2", (0.0, -0.293, 0.0), (1, 1, 0, 0), "joint3", None, 1.638),
    ("link4", "link3", (0.0525, 0.0, 0.0), (1, 1, 0, 0), "joint4", (-0.19198, 3.927), 1.727),
    ("link5", "link4", (0.0775, -0.3425, 0.0), (1, 1, 0, 0), "joint5", None, 1.320),
    ("link6", "link5", (0.0, 0.0, 0.0), (1, 1, 0, 0), "joint6", (-1.69297, 3.14159), 1.325),
    ("link7", "link6", (0.076, 0.097, 0.0), (1, -1, 0, 0), "joint7", None, 0.170),
)
ARM_JOINTS: tuple[str, ...] = tuple(b[4] for b in XARM7_CHAIN if b[4])
# Joint dynamics from the kinematics file: damping 10 (joints 1-2), 5 (3-5), 2 (6-7); armature 0.1.
JOINT_DAMPING = {"joint1": 10.0, "joint2": 10.0, "joint3": 5.0, "joint4": 5.0, "joint5": 5.0,
                 "joint6": 2.0, "joint7": 2.0}
JOINT_ARMATURE = 0.1
HOME_QPOS = (0.0, -0.247, 0.0, 0.909, 0.0, 1.156, 0.0)
"""The arm's published home pose (a seed for inverse kinematics)."""

# Visual geoms per link, in the link's frame: (type, fromto or (pos, size), radius).
_LINK_GEOMS: dict[str, tuple[tuple[str, tuple[float, ...], float], ...]] = {
    "link_base": (("cylinder", (0, 0, -0.12, 0, 0, 0.20), 0.065),),
    "link1": (("capsule", (0, 0, -0.07, 0, 0, 0.0), 0.055), ("cylinder", (0, -0.065, 0, 0, 0.065, 0), 0.052)),
    "link2": (("capsule", (0, 0, 0, 0, -0.22, 0), 0.045),),
    "link3": (("capsule", (0, 0, -0.07, 0, 0, 0), 0.045), ("capsule", (0, 0, 0, 0.0525, 0, 0), 0.045)),
    "link4": (("cylinder", (0, 0, -0.05, 0, 0, 0.05), 0.05), ("capsule", (0, 0, 0, 0.0775, -0.06, 0), 0.042),
              ("capsule", (0.0775, -0.06, 0, 0.0775, -0.26, 0), 0.040)),
    "link5": (("capsule", (0, 0, -0.08, 0, 0, 0), 0.040),),
    "link6": (("cylinder", (0, 0, -0.045, 0, 0, 0.045), 0.042), ("capsule", (0, 0, 0, 0.076, 0.02, 0), 0.038),
              ("capsule", (0.076, 0.02, 0, 0.076, 0.08, 0), 0.038)),
    "link7": (("cylinder", (0, 0, -0.02, 0, 0, 0.005), 0.038),),
}

GOAL_SHAPES = ("cylinder", "box", "dome")
"""Goal marker shapes for the hand demos, all with a footprint of about 9.5 cm."""

GOAL_COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.1, 0.1),
    "green": (0.1, 0.7, 0.2),
    "blue": (0.15, 0.3, 0.9),
    "yellow": (0.95, 0.85, 0.1),
    "purple": (0.6, 0.2, 0.75),
    "orange": (0.98, 0.5, 0.05),
}

_ARM_RGBA = (0.92, 0.92, 0.93, 1.0)
_JOINT_RGBA = (0.25, 0.25, 0.28, 1.0)


@dataclass(frozen=True)
class SceneStyle:
    """Visual parameters of a scene; the defaults are the RL scene (red cylinder goal)."""

    goal_shape: str = "cylinder"
    goal_rgb: tuple[float, float, float] = (1.0, 0.0, 0.0)
    table_rgb: tuple[float, float, float] = (0.55, 0.42, 0.30)
    floor_rgb: tuple[float, float, float] = (0.35, 0.35, 0.38)
    light_diffuse: float = 0.6
    light_dir: tuple[float, float, float] = (0.3, 0.0, -1.0)
    skin_rgb: tuple[float, float, float] = (0.87, 0.68, 0.56)
    sleeve_rgb: tuple[float, float, float] = (0.2, 0.25, 0.4)

    def __post_init__(self) -> None:
        if self.goal_shape not in GOAL_SHAPES:
            raise ValueError(f"unknown goal shape {self.goal_shape!r}; known: {', '.join(GOAL_SHAPES)}")


@dataclass(frozen=True)
class SceneOptions:
    """Structural options of a scene."""

    agent: str = "xarm"
    """``xarm`` (the robot, driven by a mocap weld) or ``hand`` (a floating mocap hand, no robot)."""
    style: SceneStyle = field(default_factory=SceneStyle)
    robot_mount: tuple[float, float, float] = ROBOT_MOUNT
    contacts: bool = False
    """Reach needs no contacts; off makes ``mj_step`` cheaper."""
    render_slices: int = 12
    """Tessellation of round geoms: fewer triangles render faster in software GL."""

    def __post_init__(self) -> None:
        if self.agent not in ("xarm", "hand"):
            raise ValueError(f"unknown scene agent {self.agent!r}; known: hand, xarm")


def _f(values: Sequence[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _rgba(rgb: Sequence[float], alpha: float = 1.0) -> str:
    return _f((*rgb[:3], alpha))


def goal_marker_xml(style: SceneStyle) -> str:
    """The goal marker geom (``goal_marker``), sitting on the table top in the goal body's frame."""
    rgba = _rgba(style.goal_rgb)
    common = f'name="goal_marker" rgba="{rgba}" contype="0" conaffinity="0"'
    if style.goal_shape == "cylinder":
        return (f'<geom {common} type="cylinder" size="{_f((GOAL_RADIUS, GOAL_HALF_HEIGHT))}" '
                f'pos="0 0 {GOAL_HALF_HEIGHT:.6g}"/>')
    if style.goal_shape == "box":
        # A square tile with about the cylinder's area (side 0.084 -> 0.0071 m^2).
        half = 0.042
        return f'<geom {common} type="box" size="{_f((half, half, 0.006))}" pos="0 0 0.006"/>'
    # dome: a flattened ellipsoid whose lower half is inside the table, so a dome shows.
    return f'<geom {common} type="ellipsoid" size="{_f((0.045, 0.045, 0.025))}" pos="0 0 0"/>'


def _arm_xml(mount: Sequence[float]) -> str:
    """The xArm7 bodies (nested), the gripper, the egocentric camera and the grasp site."""
    children: dict[str, list[tuple]] = {}
    for entry in XARM7_CHAIN:
        children.setdefault(entry[1], []).append(entry)

    def body(entry: tuple, depth: int) -> str:
        name, parent, pos, quat, joint, rng, mass = entry
        ind = "  " * depth
        if parent == "world":
            pos = (mount[0] + pos[0], mount[1] + pos[1], mount[2] + pos[2])
        attrs = f'name="{name}" pos="{_f(pos)}" gravcomp="1"'
        if quat is not None:
            attrs += f' quat="{_f(quat)}"'
        lines = [f"{ind}<body {attrs}>"]
        if joint:
            limit = f' range="{_f(rng)}"' if rng else ' limited="false"'
            lines.append(f'{ind}  <joint name="{joint}" axis="0 0 1"{limit} damping="{JOINT_DAMPING[joint]:g}" '
                         f'armature="{JOINT_ARMATURE:g}"/>')
        geoms = _LINK_GEOMS.get(name, ())
        share = mass / max(len(geoms), 1)
        for i, (gtype, fromto, radius) in enumerate(geoms):
            rgba = _JOINT_RGBA if gtype == "cylinder" else _ARM_RGBA
            lines.append(f'{ind}  <geom name="{name}_g{i}" type="{gtype}" fromto="{_f(fromto)}" size="{radius:g}" '
                         f'mass="{share:.6g}" rgba="{_rgba(rgba)}" class="arm"/>')
        for child in children.get(name, []):
            lines.append(body(child, depth + 1))
        if name == "link7":
            lines.append(_gripper_xml(depth + 1))
        lines.append(f"{ind}</body>")
        return "\n".join(lines)

    return body(children["world"][0], 2)


def _gripper_xml(depth: int) -> str:
    """A two-finger gripper: base, two fingers on driver hinges about +-x, the grasp site, the camera."""
    ind = "  " * depth
    fp = FIRST_PERSON
    dark, light = _rgba(_JOINT_RGBA), _rgba(_ARM_RGBA)
    fingers = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # Driver hinges about +-x at (0, +-0.035, 0.059), range [0, 0.85] (0 = open); a weak spring keeps
        # them open, as the reference's fixed gripper command does.
        fingers.append(f"""{ind}  <body name="{side}_finger" pos="0 {0.035 * sign:.4g} 0.059" gravcomp="1">
{ind}    <joint name="{side}_driver_joint" axis="{sign:g} 0 0" range="0 0.85" stiffness="2" damping="0.5"
{ind}           armature="0.01"/>
{ind}    <geom name="{side}_finger_g" type="box" size="0.009 0.006 0.05" pos="0 0 0.05" mass="0.05"
{ind}          rgba="{dark}" class="arm"/>
{ind}    <geom name="{side}_pad_g" type="box" size="0.015 0.004 0.0095" pos="0 {-0.008 * sign:.4g} 0.1"
{ind}          mass="0.01" rgba="0.1 0.1 0.1 1" class="arm"/>
{ind}  </body>""")
    return f"""{ind}<body name="gripper" quat="0 0 0 1" gravcomp="1">
{ind}  <geom name="gripper_g0" type="cylinder" fromto="0 0 0 0 0 0.055" size="0.042" mass="0.35" rgba="{light}"
{ind}        class="arm"/>
{ind}  <geom name="gripper_g1" type="box" size="0.022 0.05 0.012" pos="0 0 0.062" mass="0.19" rgba="{dark}"
{ind}        class="arm"/>
{ind}  <site name="grasp" pos="0 0 {GRASP_OFFSET:g}" size="0.006" group="3"/>
{ind}  <camera name="first_person" pos="{_f(fp["pos"])}" euler="{_f(fp["euler"])}" fovy="{fp["fovy"]:g}"/>
{chr(10).join(fingers)}
{ind}</body>"""


def _hand_xml(style: SceneStyle) -> str:
    """A floating right hand, palm down, fingers towards +x (the demonstrator reaches in from the robot's side).

    The mocap body ``hand`` has the gripper frame's orientation with its origin at the palm centre
    (site ``palm``). Its shapes live in a child body rotated back to world axes, so the numbers
    below read as world offsets from the palm centre (x forward, y left, z up).
    """
    fp = FIRST_PERSON
    cam_pos = (fp["pos"][0], fp["pos"][1], fp["pos"][2] - GRASP_OFFSET)
    skin = _rgba(style.skin_rgb)
    sleeve = _rgba(style.sleeve_rgb)
    fingers = []
    # index .. little: (y, length); a slight downward curl.
    for i, (y, length) in enumerate(((0.030, 0.072), (0.010, 0.080), (-0.010, 0.075), (-0.029, 0.060))):
        tip = (0.042 + length * math.cos(0.35), y, -length * math.sin(0.35))
        fingers.append(f'      <geom name="finger{i}" type="capsule" fromto="{_f((0.042, y, 0.0, *tip))}" '
                       f'size="0.0085" rgba="{skin}"/>')
    return f"""    <body name="hand" mocap="true" pos="1.3 0.3 0.66" quat="{_f(GRIPPER_QUAT)}">
      <site name="palm" size="0.006" group="3"/>
      <camera name="first_person" pos="{_f(cam_pos)}" euler="{_f(fp["euler"])}" fovy="{fp["fovy"]:g}"/>
      <body name="hand_shape" quat="{_f(GRIPPER_QUAT)}">
      <geom name="palm_g" type="box" size="0.045 0.042 0.013" rgba="{skin}"/>
{chr(10).join(fingers)}
      <geom name="thumb" type="capsule" fromto="-0.005 0.040 -0.004 0.035 0.072 -0.018" size="0.0105" rgba="{skin}"/>
      <geom name="wrist" type="capsule" fromto="-0.045 0 0.004 -0.09 0 0.02" size="0.028" rgba="{skin}"/>
      <geom name="forearm" type="capsule" fromto="-0.11 0 0.028 -0.36 0 0.14" size="0.034" rgba="{sleeve}"/>
      </body>
    </body>"""


def build_scene_xml(options: SceneOptions | None = None) -> str:
    """The MJCF string of one scene.

    Named elements callers rely on: bodies ``goal`` (mocap; geom ``goal_marker``) and either
    ``ee_mocap`` + the arm (``link1`` .. ``link7``, ``gripper``, site ``grasp``, joints ``joint1`` ..
    ``joint7``, ``left_driver_joint``) or ``hand`` (mocap; site ``palm``); cameras ``third_person``
    (world) and ``first_person`` (on the gripper or the hand).
    """
    o = options or SceneOptions()
    s = o.style
    tp = THIRD_PERSON
    contact_flag = "" if o.contacts else '<flag contact="disable"/>'
    legs = []
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        x = TABLE_POS[0] + sx * (TABLE_HALF[0] - 0.04)
        y = TABLE_POS[1] + sy * (TABLE_HALF[1] - 0.04)
        h = (TABLE_POS[2] - TABLE_HALF[2]) / 2
        legs.append(f'      <geom name="table_leg{i}" type="box" size="0.025 0.025 {h:.5g}" '
                    f'pos="{_f((x - TABLE_POS[0], y - TABLE_POS[1], h - TABLE_POS[2]))}" rgba="{_rgba(s.table_rgb)}"/>')
    agent = _arm_xml(o.robot_mount) if o.agent == "xarm" else _hand_xml(s)
    mocap = (f'    <body name="ee_mocap" mocap="true" pos="1.3 0.3 0.8" quat="{_f(EE_QUAT)}">'
             f'<site name="ee_target" size="0.005" group="3"/></body>') if o.agent == "xarm" else ""
    pedestal = ""
    if o.agent == "xarm":
        mx, my, mz = o.robot_mount
        pedestal = (f'    <geom name="pedestal" type="box" size="0.12 0.12 {mz / 2:.5g}" '
                    f'pos="{_f((mx, my, mz / 2))}" rgba="0.3 0.3 0.32 1"/>')
    equality = ('  <equality>\n    <weld name="ee_weld" body1="ee_mocap" body2="link7" relpose="0 0 0 1 0 0 0" '
                'solref="0.01 1" solimp="0.95 0.99 0.001"/>\n  </equality>') if o.agent == "xarm" else ""
    ld = np.asarray(s.light_dir, dtype=float)
    ld = ld / np.linalg.norm(ld)
    return f"""<mujoco model="xarm_reach_{o.agent}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP:g}" integrator="Euler">{contact_flag}</option>
  <visual>
    <global offwidth="640" offheight="640"/>
    <quality shadowsize="0" offsamples="0" numslices="{o.render_slices}"
             numstacks="{max(o.render_slices // 2, 3)}" numquads="1"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <map znear="0.01"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="arm">
      <geom contype="0" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="1.5 0.3 3" dir="{_f(ld)}"
           diffuse="{_f([s.light_diffuse] * 3)}" specular="0 0 0"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="{_rgba(s.floor_rgb)}"/>
    <camera name="third_person" pos="{_f(tp["pos"])}" euler="{_f(tp["euler"])}" fovy="{tp["fovy"]:g}"/>
    <body name="table" pos="{_f(TABLE_POS)}">
      <geom name="table_top" type="box" size="{_f(TABLE_HALF)}" rgba="{_rgba(s.table_rgb)}"/>
{chr(10).join(legs)}
    </body>
{pedestal}
{agent}
{mocap}
    <body name="goal" mocap="true" pos="1.605 0.3 {TABLE_TOP_Z:g}">
      {goal_marker_xml(s)}
      <site name="goal" size="0.005" group="3"/>
    </body>
  </worldbody>
{equality}
</mujoco>
"""
