"""MJCF scenes: a Franka Panda built from primitives, a table, the open push box, a pick object.

The arm is built from capsules placed on Franka's published kinematics (the Craig-convention DH table of the
Panda datasheet: d1 = 0.333, d3 = 0.316, a4 = 0.0825, a5 = -0.0825, d5 = 0.384, a7 = 0.088, flange d = 0.107,
hand rotated -45 deg about the flange z axis, all in m). Link masses follow the published identified values
(about 4.97, 0.65, 3.23, 3.59, 1.23, 1.67, 0.74 kg for links 1-7 and 0.73 kg for the hand); inertias are
those of the capsules. No meshes, so nothing is downloaded and no third-party asset licence applies.

Two tools share the hand (environments.md Sec. 1.1 and 3):
* ``"rod"``: the push rod of the reference box-pushing Panda, a cylinder of radius 0.01 m and half-length
  0.15 m centred 0.075 m below the hand origin, a site ``rod_tip`` 0.2 m down and a site ``tcp`` 0.105 m down.
* ``"gripper"``: two slide fingers (0 to 0.04 m each) with position actuators and a site ``tcp`` between the
  fingertips, 0.1034 m down (Franka's flange-to-TCP offset).

Only the tool, the table and the objects collide; the arm links are visual (the tasks keep the arm far
above the table, and skipping link contacts keeps a control step cheap).
"""

from __future__ import annotations

from typing import Literal

import mujoco

Tool = Literal["rod", "gripper"]

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_joint1", "finger_joint2")
JointLimits = Literal["reference", "franka"]
# Franka joint limits (rad), environments.md Sec. 1.4: the reward's joint-position penalty and the IK use them
Q_MIN = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
Q_MAX = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
# joint ranges (rad) of the reference MJCF (environments.md Sec. 1.1), wider than Franka's, so that the simulated
# arm can pass Q_MIN/Q_MAX and pay the joint-position penalty there instead of stopping at the limit
XML_Q_RANGE = ((-2.9671, 2.9671), (-1.8326, 1.8326), (-2.9671, 2.9671), (-3.1416, 0.0873), (-2.9671, 2.9671),
               (-0.0873, 3.8223), (-2.9671, 2.9671))
# motor force ranges (Nm) of the reference XML: the binding torque limits (environments.md Sec. 1.2)
FORCE_RANGE = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
TABLE_TOP_Z = -0.02  # m; the box base (half-height 0.01) rests with its centre at z = -0.01
FINGER_MAX = 0.04  # m, opening of one finger

# (body, parent-relative pos, quat (w x y z), capsules as (fromto, radius), mass kg)
_LINKS = (
    ("panda_link1", "0 0 0.333", "1 0 0 0", (("0 0 -0.19 0 0 -0.06", 0.06),), 4.97),
    ("panda_link2", "0 0 0", "1 -1 0 0", (("0 0 -0.06 0 0 0.06", 0.06), ("0 0 0 0 -0.2 0", 0.06)), 0.65),
    ("panda_link3", "0 -0.316 0", "1 1 0 0", (("0 0 -0.2 0 0 -0.05", 0.06), ("0 0 0 0.0825 0 0", 0.055)), 3.23),
    ("panda_link4", "0.0825 0 0", "1 1 0 0",
     (("0 0 -0.05 0 0 0.05", 0.055), ("0 0 0 -0.0825 0.1 0", 0.055)), 3.59),
    ("panda_link5", "-0.0825 0.384 0", "1 -1 0 0", (("0 0 -0.26 0 0 -0.05", 0.045),), 1.23),
    ("panda_link6", "0 0 0", "1 1 0 0", (("0 0 -0.05 0 0 0.02", 0.045), ("0 0 0 0.088 0 0", 0.04)), 1.67),
    ("panda_link7", "0.088 0 0", "1 1 0 0", (("0 0 -0.02 0 0 0.08", 0.04),), 0.74),
)
_ARMATURE = 0.1  # kg m^2 reflected rotor inertia; also keeps the 50 Hz PD loop stable on the light wrist


def _arm(tool: Tool, fingers: bool, joint_limits: JointLimits) -> str:
    """The kinematic chain from link0 to the tool as nested MJCF bodies."""
    ranges = XML_Q_RANGE if joint_limits == "reference" else tuple(zip(Q_MIN, Q_MAX))
    opening = []
    closing = []
    for i, (name, pos, quat, capsules, mass) in enumerate(_LINKS):
        geoms = "".join(
            f'<geom type="capsule" fromto="{ft}" size="{r}" mass="{mass / len(capsules):.4f}" class="visual"/>'
            for ft, r in capsules)
        lo, hi = ranges[i]
        opening.append(f'<body name="{name}" pos="{pos}" quat="{quat}">'
                       f'<joint name="{ARM_JOINTS[i]}" range="{lo} {hi}" armature="{_ARMATURE}"/>{geoms}')
        closing.append("</body>")
    hand = ['<body name="panda_hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">',
            '<geom type="box" size="0.02 0.1 0.025" pos="0 0 0.03" mass="0.73" class="visual"/>']
    if tool == "rod":
        hand += ['<body name="push_rod">',
                 '<geom name="rod" type="cylinder" size="0.01 0.15" pos="0 0 0.075" mass="0.05" class="tool"/>',
                 '<site name="rod_tip" type="box" size="0.01 0.01 0.01" pos="0 0 0.2" rgba="1 0 0 1"/>',
                 '<site name="tcp" pos="0 0 0.105" size="0.005"/>',
                 "</body>"]
    else:
        hand.append('<site name="tcp" pos="0 0 0.1034" size="0.005"/>')
        if fingers:
            for k, sign in ((1, 1), (2, -1)):
                hand += [f'<body name="finger{k}" pos="0 0 0.0584">',
                         f'<joint name="finger_joint{k}" type="slide" axis="0 {sign} 0" range="0 {FINGER_MAX}" '
                         'damping="10" armature="0.01"/>',
                         f'<geom name="finger{k}_pad" type="box" size="0.01 0.008 0.027" pos="0 {sign * 0.008} 0.027" '
                         'mass="0.015" friction="1.5 0.005 0.0001" class="tool"/>',
                         "</body>"]
    hand.append("</body>")
    return "".join(opening) + "".join(hand) + "".join(reversed(closing))


def panda_xml(tool: Tool, *, fingers: bool = True, objects: str = "", actuated: bool = True,
              name: str = "panda", joint_limits: JointLimits = "reference") -> str:
    """A complete MJCF document: table, Panda with `tool`, extra worldbody XML `objects`.

    Physics options follow environments.md Sec. 1.1: dt 0.002 s, Newton solver, elliptic cones, impratio 3.
    `actuated=False` and `fingers=False` give the kinematic model used for IK (arm joints only).
    `joint_limits`: the joint ranges, "reference" (XML_Q_RANGE, the simulated arm) or "franka" (Q_MIN/Q_MAX,
    which the reference IK clips to).
    """
    if tool not in ("rod", "gripper"):
        raise ValueError(f"tool must be 'rod' or 'gripper', got {tool!r}")
    if joint_limits not in ("reference", "franka"):
        raise ValueError(f"joint_limits must be 'reference' or 'franka', got {joint_limits!r}")
    actuators = ""
    if actuated:
        motors = "".join(f'<motor name="motor{i + 1}" joint="{j}" forcerange="{-f} {f}" ctrlrange="{-f} {f}"/>'
                         for i, (j, f) in enumerate(zip(ARM_JOINTS, FORCE_RANGE)))
        grip = ""
        if tool == "gripper" and fingers:
            # a position servo per finger, 1000 N/m, at most 20 N: a firm grasp of a light object
            grip = "".join(f'<position name="finger{k}" joint="finger_joint{k}" kp="1000" ctrlrange="0 {FINGER_MAX}" '
                           'forcerange="-20 20"/>' for k in (1, 2))
        actuators = f"<actuator>{motors}{grip}</actuator>"
    return f"""
<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" solver="Newton" cone="elliptic" impratio="3" tolerance="1e-10" iterations="50"/>
  <visual><global offwidth="640" offheight="480"/><quality shadowsize="1024"/></visual>
  <default>
    <joint axis="0 0 1"/>
    <default class="visual"><geom contype="0" conaffinity="0" rgba="0.92 0.92 0.95 1"/></default>
    <default class="tool"><geom contype="1" conaffinity="1" rgba="0.3 0.3 0.3 1"/></default>
    <default class="marker"><geom contype="0" conaffinity="0" rgba="0.1 0.8 0.2 0.5"/></default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="front" pos="1.6 0 0.9" xyaxes="0 1 0 -0.45 0 0.9"/>
    <camera name="top" pos="0.45 0 1.5" xyaxes="0 1 0 -1 0 0"/>
    <geom name="table" type="box" pos="0.45 0 {TABLE_TOP_Z - 0.01}" size="0.6 0.8 0.01" material="table"
          contype="1" conaffinity="1"/>
    <body name="panda_link0" pos="0 0 {TABLE_TOP_Z}">
      <geom type="cylinder" pos="0 0 0.07" size="0.07 0.07" class="visual"/>
      {_arm(tool, fingers, joint_limits)}
    </body>
    {objects}
  </worldbody>
  {actuators}
</mujoco>"""


def compile_xml(xml: str) -> mujoco.MjModel:
    """Compile an MJCF string (a thin wrapper so that scene errors name the scene)."""
    return mujoco.MjModel.from_xml_string(xml)
