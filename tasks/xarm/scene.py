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

The human-hand scene has no robot: the shared mocap hand (``irlbench.tasks.mujoco.hand.hand_body_xml``),
whose frame is the gripper frame put at the palm centre (site ``palm``), so the egocentric camera sits at
the same place relative to the effector point in both scenes.

``SceneOptions.task`` picks the task's objects: ``reach`` (a goal marker; the default), ``push``
(a 7 cm cube and the goal marker, spec §6.4) or ``peg`` (a peg hanging from the gripper on a
two-capsule chain and an open box, spec §6.5). In the hand scenes every object is a kinematic
mocap body (the demonstrator's motion is scripted); in the robot scenes of ``push`` and ``peg``
contacts are on and only the geoms that matter collide (table top, cube or peg, box walls, and
for ``push`` the gripper's fingers).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from irlbench.tasks.mujoco.hand import HAND_QUAT, DemoLook, hand_body_xml
from irlbench.tasks.mujoco.mjcf import numbers, rgba

# --- scene constants (reference values, spec §6.1-§6.3) ------------------------------------------

TABLE_POS = (1.555, 0.3, 0.53625)
TABLE_HALF = (0.3, 0.6, 0.04375)
TABLE_TOP_Z = TABLE_POS[2] + TABLE_HALF[2]  # 0.58
TIMESTEP = 0.002
N_SUBSTEPS = 20
CONTROL_DT = TIMESTEP * N_SUBSTEPS  # 0.04 s, 25 Hz
GRASP_OFFSET = 0.172
"""Tool-centre point below the gripper base (metres)."""
EE_QUAT = (0.0, 1.0, 0.0, 0.0)
"""Fixed orientation of the mocap / link7 (w, x, y, z): 180 degrees about x, gripper down."""
GRIPPER_QUAT = HAND_QUAT
"""The resulting gripper-base orientation in the world (link7 * (0, 0, 0, 1)); the hand scenes' hand has it."""
GOAL_RADIUS = 0.0475
GOAL_HALF_HEIGHT = 0.0015

SCENE_TASKS = ("reach", "push", "peg")
TASK_TIMESTEP = {"reach": TIMESTEP, "push": TIMESTEP, "peg": 0.001}
"""MuJoCo timestep per task: 0.002 s (Reach, Push) and 0.001 s (Peg in Box), 20 substeps each (spec §6.1)."""

# Push (spec §6.4): a heavy 7 cm cube with friction 1 and torsional friction (condim 4).
CUBE_HALF = 0.035
CUBE_DENSITY = 50000.0
CUBE_FRICTION = 1.0
FINGER_TIP_BELOW_GRASP = 0.03
"""Push's closed finger tips are 3 cm below the tool-centre point (1.4 cm above the table)."""
PUSHER_HALF = (0.02, 0.0205, 0.02)
"""Half-sizes (world axes) of the block that pushes the cube: the closed finger tips and pads."""
PUSHER_BELOW_GRASP = 0.01
"""The pusher block's centre below the tool-centre point: it spans z 0.594-0.634, across the cube's mid-height
(0.615); a friction-1 cube pushed well above or below its centre tips over."""
PUSH_SOLREF = "0.01 1"
"""Contact time constant of Push's cube and pusher (MuJoCo's default: 0.02 s)."""


def pusher_xml() -> str:
    """Push's ``pusher``: a mocap proxy of the closed finger tips, the only thing that pushes the cube.

    The env moves it with the end-effector target, interpolated over each step's substeps. Pushed
    through the compliant mocap-weld arm instead, the 17 kg, friction-1 cube sticks, slips and tips
    (the weld gives ~170 N only centimetres behind its target); a kinematic pusher moves it cleanly.
    Invisible (group 3): the arm's fingers are drawn where it is.
    """
    h = PUSHER_HALF
    return (f'    <body name="pusher" mocap="true" pos="1.3 0.3 0.624">\n'
            f'      <geom name="pusher_geom" type="box" size="{numbers(h)}" pos="0 0 {-PUSHER_BELOW_GRASP:g}" '
            f'group="3" '
            f'contype="2" conaffinity="1" solref="{PUSH_SOLREF}"/>\n    </body>')

# Peg in Box (spec §6.5).
PEG_RADIUS = 0.03
PEG_HALF_HEIGHT = 0.035
PEG_MASS = 0.1
PEG_BELOW_GRASP = 0.08
"""The peg's centre hangs 8 cm below the tool-centre point."""
CHAIN_TOP = 0.11
"""Where the chain hangs from, along the gripper's z (between the finger tips)."""
CHAIN_DAMPING = 0.1
"""Ball-joint damping (N m s/rad), about 3x critical for the hanging peg: it trails the gripper by a few cm
and settles without swinging back."""
PEG_SOLREF = "0.004 1"
"""Contact time constant of the peg (4 timesteps; MuJoCo's default 0.02 s): the arm presses a peg on a straight
chain with up to ~100 N, which would sink it through the box's 5 mm floor into the table."""
PEG_SHAPES = ("cylinder", "block", "capsule", "egg")
"""Objects the hand demos insert (appendix E.2: 4 visually distinct objects); the robot's peg is the cylinder."""
BOX_INNER_HALF = (0.065, 0.075)
"""Half-sizes (x, y) of the box interior (about 0.13 x 0.15)."""
BOX_WALL_HEIGHT = 0.08
BOX_WALL_HALF = 0.0025
"""Half-thickness of the box's five thin walls."""
BOX_BASE_Z = 0.62
"""Height of the box body's origin (the reference's box position; the walls span z 0.58 to 0.66)."""
BOX_GOAL_OFFSET = (0.0, 0.075, -0.035)
"""Goal = box position + this: the interior centre, on the box's floor (spec §6.5)."""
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
    object_rgb: tuple[float, float, float] = (0.15, 0.35, 0.85)
    """Push's cube and Peg in Box's peg."""
    peg_shape: str = "cylinder"
    """Peg in Box's object, one of ``PEG_SHAPES``."""
    box_rgb: tuple[float, float, float] = (0.3, 0.65, 0.35)
    """Peg in Box's box."""

    @classmethod
    def of_look(cls, look: DemoLook, **fields: object) -> SceneStyle:
        """The style of a hand demo: what ``look`` drew, and ``fields``."""
        drawn = {k: v for k, v in asdict(look).items() if v is not None}
        return cls(**drawn, **fields)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        if self.goal_shape not in GOAL_SHAPES:
            raise ValueError(f"unknown goal shape {self.goal_shape!r}; known: {', '.join(GOAL_SHAPES)}")
        if self.peg_shape not in PEG_SHAPES:
            raise ValueError(f"unknown peg shape {self.peg_shape!r}; known: {', '.join(PEG_SHAPES)}")


@dataclass(frozen=True)
class SceneOptions:
    """Structural options of a scene."""

    agent: str = "xarm"
    """``xarm`` (the robot, driven by a mocap weld) or ``hand`` (a floating mocap hand, no robot)."""
    style: SceneStyle = field(default_factory=SceneStyle)
    robot_mount: tuple[float, float, float] = ROBOT_MOUNT
    render_slices: int = 12
    """Tessellation of round geoms: fewer triangles render faster in software GL."""
    task: str = "reach"
    """The task's objects: ``reach``, ``push`` or ``peg``. Only the robot scenes of push and peg have contacts
    (Reach needs none, and the hand scenes are kinematic: without contacts ``mj_step`` is cheaper)."""

    def __post_init__(self) -> None:
        if self.agent not in ("xarm", "hand"):
            raise ValueError(f"unknown scene agent {self.agent!r}; known: hand, xarm")
        if self.task not in SCENE_TASKS:
            raise ValueError(f"unknown scene task {self.task!r}; known: {', '.join(SCENE_TASKS)}")


def goal_marker_xml(style: SceneStyle) -> str:
    """The goal marker geom (``goal_marker``), sitting on the table top in the goal body's frame."""
    common = f'name="goal_marker" rgba="{rgba(style.goal_rgb)}" contype="0" conaffinity="0"'
    if style.goal_shape == "cylinder":
        return (f'<geom {common} type="cylinder" size="{numbers((GOAL_RADIUS, GOAL_HALF_HEIGHT))}" '
                f'pos="0 0 {GOAL_HALF_HEIGHT:.6g}"/>')
    if style.goal_shape == "box":
        # A square tile with about the cylinder's area (side 0.084 -> 0.0071 m^2).
        half = 0.042
        return f'<geom {common} type="box" size="{numbers((half, half, 0.006))}" pos="0 0 0.006"/>'
    # dome: a flattened ellipsoid whose lower half is inside the table, so a dome shows.
    return f'<geom {common} type="ellipsoid" size="{numbers((0.045, 0.045, 0.025))}" pos="0 0 0"/>'


def _arm_xml(mount: Sequence[float], task: str = "reach", style: SceneStyle | None = None) -> str:
    """The xArm7 bodies (nested), the gripper, the egocentric camera and the grasp site."""
    children: dict[str, list[tuple]] = {}
    for entry in XARM7_CHAIN:
        children.setdefault(entry[1], []).append(entry)

    def body(entry: tuple, depth: int) -> str:
        name, parent, pos, quat, joint, rng, mass = entry
        ind = "  " * depth
        if parent == "world":
            pos = (mount[0] + pos[0], mount[1] + pos[1], mount[2] + pos[2])
        attrs = f'name="{name}" pos="{numbers(pos)}" gravcomp="1"'
        if quat is not None:
            attrs += f' quat="{numbers(quat)}"'
        lines = [f"{ind}<body {attrs}>"]
        if joint:
            limit = f' range="{numbers(rng)}"' if rng else ' limited="false"'
            lines.append(f'{ind}  <joint name="{joint}" axis="0 0 1"{limit} damping="{JOINT_DAMPING[joint]:g}" '
                         f'armature="{JOINT_ARMATURE:g}"/>')
        geoms = _LINK_GEOMS.get(name, ())
        share = mass / max(len(geoms), 1)
        for i, (gtype, fromto, radius) in enumerate(geoms):
            colour = _JOINT_RGBA if gtype == "cylinder" else _ARM_RGBA
            lines.append(f'{ind}  <geom name="{name}_g{i}" type="{gtype}" fromto="{numbers(fromto)}" size="{radius:g}" '
                         f'mass="{share:.6g}" rgba="{rgba(colour)}" class="arm"/>')
        for child in children.get(name, []):
            lines.append(body(child, depth + 1))
        if name == "link7":
            lines.append(_gripper_xml(depth + 1, task, style or SceneStyle()))
        lines.append(f"{ind}</body>")
        return "\n".join(lines)

    return body(children["world"][0], 2)


def _gripper_xml(depth: int, task: str = "reach", style: SceneStyle | None = None) -> str:
    """A two-finger gripper: base, two fingers on driver hinges about +-x, the grasp site, the camera.

    ``push``: the fingers are rigid boxes that reach just past the grasp site, drawn only (see
    ``_gripper_extras_xml``). ``peg``: Reach's gripper with the peg's chain hanging from it.
    """
    ind = "  " * depth
    dark, light = rgba(_JOINT_RGBA), rgba(_ARM_RGBA)
    fingers = []
    for side, sign in (("left", 1.0), ("right", -1.0)) if task != "push" else ():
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
{ind}  {_first_person_xml(FIRST_PERSON["pos"])}
{chr(10).join(fingers)}{_gripper_extras_xml(depth + 1, task, style or SceneStyle())}
{ind}</body>"""


def _gripper_extras_xml(depth: int, task: str, style: SceneStyle) -> str:
    """Push's rigid fingers or Peg in Box's chain and peg, in the gripper frame (z down); empty for Reach."""
    if task == "reach":
        return ""
    ind = "  " * depth
    dark = rgba(_JOINT_RGBA)
    if task == "push":
        # Closed, rigid fingers (no driver joints), as gym's FetchPush blocks its gripper: the reference's
        # gripper command is fixed. They are visual only: the cube is pushed by the ``pusher`` proxy.
        top, tip = 0.059, GRASP_OFFSET + FINGER_TIP_BELOW_GRASP
        half, mid = (tip - top) / 2, (tip + top) / 2
        lines = []
        for side, sign in (("left", 1.0), ("right", -1.0)):
            lines.append(f'{ind}<geom name="{side}_finger_g" type="box" size="0.009 0.006 {half:.6g}" '
                         f'pos="0 {0.0065 * sign:.4g} {mid:.6g}" mass="0.05" rgba="{dark}" class="arm"/>')
            lines.append(f'{ind}<geom name="{side}_pad_g" type="box" size="0.015 0.004 0.0095" '
                         f'pos="0 {0.0165 * sign:.4g} {tip - 0.012:.6g}" mass="0.01" rgba="0.1 0.1 0.1 1" '
                         f'class="arm"/>')
        return "\n" + "\n".join(lines)
    # peg: two capsules on ball joints, the peg rigidly at the end, its centre PEG_BELOW_GRASP below the grasp site.
    link = (GRASP_OFFSET + PEG_BELOW_GRASP - PEG_HALF_HEIGHT - CHAIN_TOP) / 2
    joint = f'type="ball" damping="{CHAIN_DAMPING:g}" armature="0.0001"'
    return f"""
{ind}<body name="chain1" pos="0 0 {CHAIN_TOP:g}">
{ind}  <joint name="chain1_joint" {joint}/>
{ind}  <geom name="chain1_g" type="capsule" fromto="0 0 0 0 0 {link:.6g}" size="0.004" mass="0.005" rgba="{dark}"/>
{ind}  <body name="chain2" pos="0 0 {link:.6g}">
{ind}    <joint name="chain2_joint" {joint}/>
{ind}    <geom name="chain2_g" type="capsule" fromto="0 0 0 0 0 {link:.6g}" size="0.004" mass="0.005" rgba="{dark}"/>
{ind}    <body name="peg" pos="0 0 {link + PEG_HALF_HEIGHT:.6g}">
{ind}      {peg_geom_xml(style, collide=True)}
{ind}      <site name="peg" size="0.005" group="3"/>
{ind}    </body>
{ind}  </body>
{ind}</body>"""


def peg_geom_xml(style: SceneStyle, collide: bool) -> str:
    """The peg geom ``peg_geom`` (its axis along the body's z); the robot's peg is the cylinder."""
    common = f'name="peg_geom" rgba="{rgba(style.object_rgb)}" mass="{PEG_MASS:g}"'
    if collide:
        common += f' contype="1" conaffinity="3" condim="4" solref="{PEG_SOLREF}"'
    else:
        common += ' contype="0" conaffinity="0"'
    shape = style.peg_shape
    if shape == "cylinder":
        return f'<geom {common} type="cylinder" size="{numbers((PEG_RADIUS, PEG_HALF_HEIGHT))}"/>'
    if shape == "block":
        return f'<geom {common} type="box" size="0.027 0.027 {PEG_HALF_HEIGHT:g}"/>'
    if shape == "capsule":
        return f'<geom {common} type="capsule" size="0.026 0.012"/>'
    return f'<geom {common} type="ellipsoid" size="0.03 0.03 0.04"/>'  # egg


def cube_xml(style: SceneStyle, dynamic: bool) -> str:
    """Push's cube: body ``object`` (a free body in the robot scene, a mocap body in the hand scene)."""
    colour = rgba(style.object_rgb)
    z = TABLE_TOP_Z + CUBE_HALF
    if dynamic:
        head = f'<body name="object" pos="1.355 0.3 {z:.6g}">\n      <freejoint name="object_joint"/>'
        geom = (f'<geom name="object_geom" type="box" size="{numbers([CUBE_HALF] * 3)}" density="{CUBE_DENSITY:g}" '
                f'friction="{CUBE_FRICTION:g} 0.005 0.0001" condim="4" solref="{PUSH_SOLREF}" rgba="{colour}" '
                f'contype="1" conaffinity="3"/>')
    else:
        head = f'<body name="object" mocap="true" pos="1.355 0.3 {z:.6g}">'
        geom = f'<geom name="object_geom" type="box" size="{numbers([CUBE_HALF] * 3)}" rgba="{colour}"/>'
    return f"""    {head}
      {geom}
      <site name="object" size="0.005" group="3"/>
    </body>"""


BOX_WALLS = ("box_bottom", "box_wall_left", "box_wall_right", "box_wall_near", "box_wall_far")


def box_xml(style: SceneStyle, collide: bool) -> str:
    """Peg in Box's open box: mocap body ``box`` (placed per episode), five thin walls and site ``goal``.

    The box position is the reference's: the interior spans y in [0, 0.15] and z in [-0.035, 0.04]
    of the box frame, so the interior centre on the floor is at ``BOX_GOAL_OFFSET``.
    """
    ix, iy = BOX_INNER_HALF
    t = BOX_WALL_HALF
    hz = BOX_WALL_HEIGHT / 2
    bottom_z = BOX_GOAL_OFFSET[2] - t
    cy = BOX_GOAL_OFFSET[1]
    col = ' contype="2" conaffinity="1"' if collide else ""
    colour = rgba(style.box_rgb)
    walls = [
        ("box_bottom", (ix + 2 * t, iy + 2 * t, t), (0.0, cy, bottom_z)),
        ("box_wall_left", (t, iy + 2 * t, hz), (-(ix + t), cy, 0.0)),
        ("box_wall_right", (t, iy + 2 * t, hz), (ix + t, cy, 0.0)),
        ("box_wall_near", (ix, t, hz), (0.0, cy - iy - t, 0.0)),
        ("box_wall_far", (ix, t, hz), (0.0, cy + iy + t, 0.0)),
    ]
    geoms = "\n".join(f'      <geom name="{n}" type="box" size="{numbers(size)}" pos="{numbers(pos)}" '
                      f'rgba="{colour}"{col}/>' for n, size, pos in walls)
    return f"""    <body name="box" mocap="true" pos="1.605 0.3 {BOX_BASE_Z:g}">
{geoms}
      <site name="goal" pos="{numbers(BOX_GOAL_OFFSET)}" size="0.005" group="3"/>
    </body>"""


def _first_person_xml(pos: Sequence[float]) -> str:
    """The egocentric camera ``first_person`` at ``pos`` in the gripper frame (or the hand's, the same frame)."""
    fp = FIRST_PERSON
    return f'<camera name="first_person" pos="{numbers(pos)}" euler="{numbers(fp["euler"])}" fovy="{fp["fovy"]:g}"/>'


HAND_START = (1.3, 0.3, 0.66)
"""Where the hand scenes' hand is built (demos move it at once)."""
HAND_CAMERA_POS = (FIRST_PERSON["pos"][0], FIRST_PERSON["pos"][1], FIRST_PERSON["pos"][2] - GRASP_OFFSET)
"""The egocentric camera in the hand frame: where it is on the gripper, relative to the tool-centre point."""


def _hand_xml(style: SceneStyle, task: str) -> str:
    """The hand scene's hand: with the egocentric camera on it (Reach), or on the mocap body ``hand_camera``.

    Push's and Peg in Box's hands turn about z while pushing; ``hand_camera`` is placed at the palm centre with
    the gripper's fixed orientation (``HandScene.set_body("hand", ...)`` moves it along), so the view keeps the
    robot's egocentric heading.
    """
    if task == "reach":
        camera = _first_person_xml(HAND_CAMERA_POS)
        return hand_body_xml(style.skin_rgb, style.sleeve_rgb, pos=HAND_START, camera=camera)
    return (hand_body_xml(style.skin_rgb, style.sleeve_rgb, pos=HAND_START) + "\n"
            f'    <body name="hand_camera" mocap="true" pos="{numbers(HAND_START)}" quat="{numbers(GRIPPER_QUAT)}">\n'
            f"      {_first_person_xml(HAND_CAMERA_POS)}\n"
            "    </body>")


def build_scene_xml(options: SceneOptions | None = None) -> str:
    """The MJCF string of one scene.

    Named elements callers rely on: bodies ``goal`` (mocap; geom ``goal_marker``) and either
    ``ee_mocap`` + the arm (``link1`` .. ``link7``, ``gripper``, site ``grasp``, joints ``joint1`` ..
    ``joint7``, ``left_driver_joint``) or ``hand`` (mocap; site ``palm``); cameras ``third_person``
    (world) and ``first_person`` (on the gripper or the hand).

    ``push`` adds body ``object`` (free joint ``object_joint`` in the robot scene, mocap in the hand
    scene; geom ``object_geom``, site ``object``); its fingers have no joints. ``peg`` adds body
    ``peg`` (geom ``peg_geom``, site ``peg``; on the chain ``chain1``/``chain2`` under the gripper,
    or a mocap body in the hand scene) and the mocap body ``box`` (walls ``BOX_WALLS``, site
    ``goal``) instead of the goal marker.
    """
    o = options or SceneOptions()
    s = o.style
    tp = THIRD_PERSON
    robot_contacts = o.agent == "xarm" and o.task != "reach"
    contact_flag = "" if robot_contacts else '<flag contact="disable"/>'
    table_contact = ' contype="2" conaffinity="1"' if robot_contacts else ""
    legs = []
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        x = TABLE_POS[0] + sx * (TABLE_HALF[0] - 0.04)
        y = TABLE_POS[1] + sy * (TABLE_HALF[1] - 0.04)
        h = (TABLE_POS[2] - TABLE_HALF[2]) / 2
        legs.append(f'      <geom name="table_leg{i}" type="box" size="0.025 0.025 {h:.5g}" '
                    f'pos="{numbers((x - TABLE_POS[0], y - TABLE_POS[1], h - TABLE_POS[2]))}" '
                    f'rgba="{rgba(s.table_rgb)}"/>')
    if o.agent == "xarm":
        agent = _arm_xml(o.robot_mount, o.task, s)
    else:
        agent = _hand_xml(s, o.task)
    objects = ""
    if o.task == "push":
        objects = cube_xml(s, dynamic=o.agent == "xarm")
        if o.agent == "xarm":
            objects += "\n" + pusher_xml()
    elif o.task == "peg":
        objects = box_xml(s, collide=o.agent == "xarm")
        if o.agent == "hand":  # the held object: kinematic, posed with the hand
            objects += f"""
    <body name="peg" mocap="true" pos="1.3 0.3 0.6">
      {peg_geom_xml(s, collide=False)}
      <site name="peg" size="0.005" group="3"/>
    </body>"""
    goal = "" if o.task == "peg" else f"""
    <body name="goal" mocap="true" pos="1.605 0.3 {TABLE_TOP_Z:g}">
      {goal_marker_xml(s)}
      <site name="goal" size="0.005" group="3"/>
    </body>"""
    if objects:
        goal = "\n" + objects + goal
    mocap = (f'    <body name="ee_mocap" mocap="true" pos="1.3 0.3 0.8" quat="{numbers(EE_QUAT)}">'
             f'<site name="ee_target" size="0.005" group="3"/></body>') if o.agent == "xarm" else ""
    pedestal = ""
    if o.agent == "xarm":
        mx, my, mz = o.robot_mount
        pedestal = (f'    <geom name="pedestal" type="box" size="0.12 0.12 {mz / 2:.5g}" '
                    f'pos="{numbers((mx, my, mz / 2))}" rgba="0.3 0.3 0.32 1"/>')
    equality = ('  <equality>\n    <weld name="ee_weld" body1="ee_mocap" body2="link7" relpose="0 0 0 1 0 0 0" '
                'solref="0.01 1" solimp="0.95 0.99 0.001"/>\n  </equality>') if o.agent == "xarm" else ""
    ld = np.asarray(s.light_dir, dtype=float)
    ld = ld / np.linalg.norm(ld)
    return f"""<mujoco model="xarm_{o.task}_{o.agent}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TASK_TIMESTEP[o.task]:g}" integrator="Euler">{contact_flag}</option>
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
    <light name="sun" directional="true" castshadow="false" pos="1.5 0.3 3" dir="{numbers(ld)}"
           diffuse="{numbers([s.light_diffuse] * 3)}" specular="0 0 0"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="{rgba(s.floor_rgb)}"{table_contact}/>
    <camera name="third_person" pos="{numbers(tp["pos"])}" euler="{numbers(tp["euler"])}" fovy="{tp["fovy"]:g}"/>
    <body name="table" pos="{numbers(TABLE_POS)}">
      <geom name="table_top" type="box" size="{numbers(TABLE_HALF)}" rgba="{rgba(s.table_rgb)}"{table_contact}/>
{chr(10).join(legs)}
    </body>
{pedestal}
{agent}
{mocap}{goal}
  </worldbody>
{equality}
</mujoco>
"""
