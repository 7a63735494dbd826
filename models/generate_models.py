"""Generate the primitive-shape model files of the ``cowlift_models`` package.

Every model of the workcell is built from boxes and cylinders whose sizes are listed below; this
script turns those lists into URDF/SDF text and computes each link's inertia from its shapes
(uniform density over the union of the link's primitives, overlaps ignored):

    I_Lo = Σ_k (m_k / V) · V_k · [I_k,cm + (|p_k|² 1 − p_k p_kᵀ)],   m = link mass, V = Σ_k V_k,

then re-expressed about the link's centre of mass. Run it from the repository root after changing
a number:

    .venv/bin/python models/generate_models.py          # rewrite the files
    .venv/bin/python models/generate_models.py --check  # exit 1 if a file is out of date

``tests/test_models.py`` runs the check, so the shipped files never drift from this source.

Frame conventions (all right-handed, SI units):
- CRX-25iA link frames sit on their joint axes and are parallel to the world frame at q = 0.
  ``flange`` is at the centre of the flange face with +x out of the face (ROS-Industrial
  ``flange`` convention); ``tool0`` is the same point with +z out of the face and +x along the
  flange frame's +z (rpy (π, −π/2, 0) from ``flange``, as ROS-Industrial's FANUC ``tool0``).
  ``flange`` and the joint axes are fanuc_description's (``crx30ia_urdf_macro.xacro``).
  The frames of the pose a FANUC controller reports (REFERENCE.md §7): ``fanuc_world`` on
  ``base_link`` at the J2 axis height (FANUC's world frame, fanuc_description's ``wbase``) and
  ``faceplate``, the flange rotated by rpy (π, −π/2, 0) (FANUC's faceplate, fanuc_description's
  ``fanuc_flange``; the same frame as ``tool0``).
- Tools (FT 300, 2F-140) have +z along the tool axis, away from the robot; ``mount`` is the face
  on the robot side. ``tcp`` has +z along the approach direction, +x along the part (the fingers
  close along ±y).
- The cowl lip body frame is at the centre line of its near end, +z up when held, the centre line
  starting along +x and curving toward −y. ``grasp`` coincides with the gripper ``tcp`` (+z down
  into the part); ``handle`` is the human's end (+z up, +x along the centre line).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MODELS_DIR = Path(__file__).resolve().parent

# ----------------------------------------------------------------------------------------------
# Primitive shapes and inertia
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box:
    """Box of edge lengths ``size_m`` centred at ``xyz_m`` (link frame), yawed by ``yaw_rad``."""

    size_m: tuple[float, float, float]
    xyz_m: tuple[float, float, float]
    yaw_rad: float = 0.0

    @property
    def volume(self) -> float:
        return float(np.prod(self.size_m))

    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def inertia_cm_per_kg(self) -> np.ndarray:
        """Unit rotational inertia about the centre, in the link frame (m²)."""
        a, b, c = self.size_m
        local = np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) / 12.0
        r = self.rotation()
        return r @ local @ r.T

    def rpy(self) -> tuple[float, float, float]:
        return (0.0, 0.0, self.yaw_rad)


@dataclass(frozen=True)
class Cylinder:
    """Solid cylinder (``radius_m``, ``length_m``) along link axis ``axis``, centre ``xyz_m``."""

    radius_m: float
    length_m: float
    axis: str  # "x", "y" or "z"
    xyz_m: tuple[float, float, float]

    @property
    def volume(self) -> float:
        return math.pi * self.radius_m**2 * self.length_m

    def inertia_cm_per_kg(self) -> np.ndarray:
        r, h = self.radius_m, self.length_m
        radial = (3.0 * r * r + h * h) / 12.0
        axial = r * r / 2.0
        idx = "xyz".index(self.axis)
        diag = [radial, radial, radial]
        diag[idx] = axial
        return np.diag(diag)

    def rpy(self) -> tuple[float, float, float]:
        # URDF/SDF cylinders lie along their own z axis.
        return {"x": (0.0, math.pi / 2, 0.0), "y": (math.pi / 2, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}[
            self.axis
        ]


Shape = Box | Cylinder


def link_inertia(mass_kg: float, shapes: list[Shape]) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (m) and rotational inertia about it (kg·m², link axes) of uniform shapes."""
    volumes = np.array([s.volume for s in shapes])
    masses = mass_kg * volumes / volumes.sum()
    centres = np.array([s.xyz_m for s in shapes], dtype=float)
    com = (masses[:, None] * centres).sum(axis=0) / mass_kg
    inertia = np.zeros((3, 3))
    for m_k, s, p in zip(masses, shapes, centres, strict=True):
        d = p - com
        inertia += m_k * s.inertia_cm_per_kg() + m_k * (d @ d * np.eye(3) - np.outer(d, d))
    return com, inertia


def _fmt(values) -> str:
    out = []
    for v in values:
        v = round(float(v), 10)
        out.append("0" if v == 0 else f"{v:.10g}")
    return " ".join(out)


# ----------------------------------------------------------------------------------------------
# FANUC CRX-25iA (URDF)
# ----------------------------------------------------------------------------------------------

DEG = math.pi / 180.0


@dataclass(frozen=True)
class RobotJoint:
    name: str
    parent: str
    child: str
    xyz_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    limit_deg: float
    velocity_deg_s: float
    effort_Nm: float


#: Link masses (kg): 133 kg in total, heavier at the base (motors of J1/J2 and the base casting).
CRX_LINK_MASS_KG = {
    "base_link": 28.0,
    "link_1": 30.0,
    "link_2": 32.0,
    "link_3": 14.0,
    "link_4": 15.0,
    "link_5": 12.0,
    "link_6": 2.0,
}

#: Collision/visual primitives of each link, in the link frame (on the joint axis, world-parallel
#: at q = 0). Base column r 0.135 m; J1 column r 0.115 m; J2 housing r 0.12 m; upper arm r 0.085 m;
#: elbow housing r 0.10 m; forearm r 0.07 m; J5 housings r 0.08 m; J6 housing r 0.065 m.
CRX_LINK_SHAPES: dict[str, list[Shape]] = {
    "base_link": [Cylinder(0.135, 0.12, "z", (0.0, 0.0, 0.06))],
    "link_1": [Cylinder(0.115, 0.25, "z", (0.0, 0.0, 0.245))],
    "link_2": [
        Cylinder(0.12, 0.26, "y", (0.0, 0.0, 0.0)),
        Cylinder(0.085, 0.95, "z", (0.0, 0.0, 0.475)),
    ],
    "link_3": [
        Cylinder(0.10, 0.22, "y", (0.0, 0.0, 0.0)),
        Cylinder(0.075, 0.20, "x", (0.10, 0.0, 0.0)),
    ],
    "link_4": [
        Cylinder(0.07, 0.55, "x", (0.275, 0.0, 0.0)),
        Cylinder(0.08, 0.16, "y", (0.55, -0.01, 0.0)),
    ],
    "link_5": [
        Cylinder(0.08, 0.17, "y", (0.0, -0.185, 0.0)),
        Cylinder(0.065, 0.165, "x", (0.0825, -0.185, 0.0)),
    ],
    "link_6": [Cylinder(0.05, 0.015, "x", (-0.0075, 0.0, 0.0))],
}

#: Joint origins (parent link frame, m), axes, ranges (±deg), speeds (deg/s), efforts (N·m).
#: J2 is 0.370 m above the base, the upper arm 0.950 m along z, the forearm 0.750 m along x
#: (J3→J4 0.200 m + J4→J5 0.550 m), the wrist offset 0.185 m along −y and J5→flange 0.180 m.
CRX_JOINTS = [
    RobotJoint("joint_1", "base_link", "link_1", (0, 0, 0), (0, 0, 1), 179.9, 80, 1500),
    RobotJoint("joint_2", "link_1", "link_2", (0, 0, 0.370), (0, 1, 0), 179.9, 80, 1500),
    RobotJoint("joint_3", "link_2", "link_3", (0, 0, 0.950), (0, -1, 0), 270.0, 120, 700),
    RobotJoint("joint_4", "link_3", "link_4", (0.200, 0, 0), (-1, 0, 0), 190.0, 180, 150),
    RobotJoint("joint_5", "link_4", "link_5", (0.550, 0, 0), (0, -1, 0), 179.9, 180, 150),
    RobotJoint("joint_6", "link_5", "link_6", (0.180, -0.185, 0), (-1, 0, 0), 225.0, 180, 120),
]

#: FANUC's world frame (the frame of the Stream Motion status pose, REFERENCE.md §7): on the J1
#: axis at the height of the J2 axis (0.370 m), axes parallel to ``base_link``'s.
FANUC_WORLD_Z_M = CRX_JOINTS[0].xyz_m[2] + CRX_JOINTS[1].xyz_m[2]
#: FANUC's faceplate in the model's ``flange`` frame (roll, pitch, yaw, rad): +z out of the face,
#: +x along the flange frame's +z (fanuc_description's ``fanuc_flange``).
FACEPLATE_RPY_RAD = (math.pi, -math.pi / 2, 0.0)

_COLORS = {
    "white": "0.92 0.92 0.90 1",
    "green": "0.35 0.65 0.30 1",
    "dark": "0.20 0.20 0.22 1",
    "grey": "0.60 0.60 0.62 1",
    "wood": "0.70 0.55 0.38 1",
    "steel": "0.45 0.48 0.52 1",
    "lip": "0.80 0.80 0.85 1",
    "floor": "0.85 0.85 0.80 1",
}


def _urdf_geometry(shape: Shape) -> str:
    if isinstance(shape, Box):
        return f'<box size="{_fmt(shape.size_m)}"/>'
    return f'<cylinder radius="{_fmt([shape.radius_m])}" length="{_fmt([shape.length_m])}"/>'


def crx25ia_urdf() -> str:
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by models/generate_models.py: edit that file, not this one. -->",
        "<!-- FANUC CRX-25iA, primitive shapes; kinematics, ranges, speeds and efforts from the",
        "     public datasheet figures. q3 is the URDF-style (independent) elbow angle. -->",
        '<robot name="crx25ia">',
    ]
    for name in CRX_LINK_MASS_KG:
        shapes = CRX_LINK_SHAPES[name]
        com, inertia = link_inertia(CRX_LINK_MASS_KG[name], shapes)
        colour = {"link_1": "green", "link_6": "dark"}.get(name, "white")
        lines.append(f'  <link name="{name}">')
        lines.append("    <inertial>")
        lines.append(f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>')
        lines.append(f'      <mass value="{_fmt([CRX_LINK_MASS_KG[name]])}"/>')
        lines.append(
            f'      <inertia ixx="{_fmt([inertia[0, 0]])}" ixy="{_fmt([inertia[0, 1]])}" '
            f'ixz="{_fmt([inertia[0, 2]])}" iyy="{_fmt([inertia[1, 1]])}" '
            f'iyz="{_fmt([inertia[1, 2]])}" izz="{_fmt([inertia[2, 2]])}"/>'
        )
        lines.append("    </inertial>")
        for k, shape in enumerate(shapes):
            origin = f'<origin xyz="{_fmt(shape.xyz_m)}" rpy="{_fmt(shape.rpy())}"/>'
            geom = _urdf_geometry(shape)
            lines.append(f'    <visual name="{name}_visual_{k}">')
            lines.append(f"      {origin}")
            lines.append(f"      <geometry>{geom}</geometry>")
            lines.append(
                f'      <material name="{colour}"><color rgba="{_COLORS[colour]}"/></material>'
            )
            lines.append("    </visual>")
            lines.append(f'    <collision name="{name}_collision_{k}">')
            lines.append(f"      {origin}")
            lines.append(f"      <geometry>{geom}</geometry>")
            lines.append("    </collision>")
        lines.append("  </link>")
    for j in CRX_JOINTS:
        lim = j.limit_deg * DEG
        lines += [
            f'  <joint name="{j.name}" type="revolute">',
            f'    <parent link="{j.parent}"/>',
            f'    <child link="{j.child}"/>',
            f'    <origin xyz="{_fmt(j.xyz_m)}" rpy="0 0 0"/>',
            f'    <axis xyz="{_fmt(j.axis)}"/>',
            f'    <limit lower="{_fmt([-lim])}" upper="{_fmt([lim])}" '
            f'effort="{_fmt([j.effort_Nm])}" velocity="{_fmt([j.velocity_deg_s * DEG])}"/>',
            "  </joint>",
        ]
    for j in CRX_JOINTS:
        lines += [
            f'  <transmission name="{j.name}_transmission" type="SimpleTransmission">',
            f'    <actuator name="{j.name}_motor"/>',
            f'    <joint name="{j.name}"/>',
            "    <mechanicalReduction>1</mechanicalReduction>",
            "  </transmission>",
        ]
    lines += [
        "  <!-- Flange face centre, +x out of the face (ROS-Industrial 'flange'). -->",
        '  <frame name="flange" link="link_6" xyz="0 0 0" rpy="0 0 0"/>',
        "  <!-- Same point, +z out of the face: the mounting frame for tools. -->",
        f'  <frame name="tool0" link="link_6" xyz="0 0 0" rpy="{_fmt([math.pi, -math.pi / 2])} 0"/>',
        "  <!-- J1/J2 axes intersection (0.370 m above the base). -->",
        '  <frame name="shoulder" link="link_1" xyz="0 0 0.37" rpy="0 0 0"/>',
        "  <!-- FANUC's world frame (the Stream Motion status pose's): on the J1 axis at the",
        "       height of the J2 axis, axes parallel to base_link's (fanuc_description 'wbase'). -->",
        f'  <frame name="fanuc_world" link="base_link" xyz="0 0 {_fmt([FANUC_WORLD_Z_M])}" rpy="0 0 0"/>',
        "  <!-- FANUC's faceplate (the status pose's): the flange rotated by rpy (180, -90, 0) deg,",
        "       +z out of the face (fanuc_description 'fanuc_flange'; the same frame as tool0). -->",
        f'  <frame name="faceplate" link="link_6" xyz="0 0 0" rpy="{_fmt(FACEPLATE_RPY_RAD)}"/>',
        "</robot>",
        "",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# SDF helpers for the tools, part and scene
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SdfLink:
    name: str
    mass_kg: float
    shapes: list[Shape]
    colour: str
    pose_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SdfFrame:
    name: str
    attached_to: str
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    comment: str = ""


def _sdf_geometry(shape: Shape) -> str:
    if isinstance(shape, Box):
        return f"<box><size>{_fmt(shape.size_m)}</size></box>"
    return (
        f"<cylinder><radius>{_fmt([shape.radius_m])}</radius>"
        f"<length>{_fmt([shape.length_m])}</length></cylinder>"
    )


def sdf_model(
    name: str,
    description: str,
    links: list[SdfLink],
    frames: list[SdfFrame],
    fixed_joints: list[tuple[str, str, str]] = (),
) -> str:
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by models/generate_models.py: edit that file, not this one. -->",
        f"<!-- {description} -->",
        '<sdf version="1.9">',
        f'  <model name="{name}">',
    ]
    for link in links:
        lines.append(f'    <link name="{link.name}">')
        lines.append(f"      <pose>{_fmt(link.pose_m)} 0 0 0</pose>")
        com, inertia = link_inertia(link.mass_kg, link.shapes)
        lines += [
            "      <inertial>",
            f"        <pose>{_fmt(com)} 0 0 0</pose>",
            f"        <mass>{_fmt([link.mass_kg])}</mass>",
            "        <inertia>",
            f"          <ixx>{_fmt([inertia[0, 0]])}</ixx><ixy>{_fmt([inertia[0, 1]])}</ixy>"
            f"<ixz>{_fmt([inertia[0, 2]])}</ixz>",
            f"          <iyy>{_fmt([inertia[1, 1]])}</iyy><iyz>{_fmt([inertia[1, 2]])}</iyz>"
            f"<izz>{_fmt([inertia[2, 2]])}</izz>",
            "        </inertia>",
            "      </inertial>",
        ]
        for k, shape in enumerate(link.shapes):
            pose = f"<pose>{_fmt(shape.xyz_m)} {_fmt(shape.rpy())}</pose>"
            geom = _sdf_geometry(shape)
            lines += [
                f'      <visual name="{link.name}_visual_{k}">',
                f"        {pose}",
                f"        <geometry>{geom}</geometry>",
                f"        <material><diffuse>{_COLORS[link.colour]}</diffuse></material>",
                "      </visual>",
                f'      <collision name="{link.name}_collision_{k}">',
                f"        {pose}",
                f"        <geometry>{geom}</geometry>",
                "      </collision>",
            ]
        lines.append("    </link>")
    for jname, parent, child in fixed_joints:
        lines += [
            f'    <joint name="{jname}" type="fixed">',
            f"      <parent>{parent}</parent>",
            f"      <child>{child}</child>",
            "    </joint>",
        ]
    for f in frames:
        if f.comment:
            lines.append(f"    <!-- {f.comment} -->")
        lines += [
            f'    <frame name="{f.name}" attached_to="{f.attached_to}">',
            f'      <pose relative_to="{f.attached_to}">{_fmt(f.xyz_m)} {_fmt(f.rpy_rad)}</pose>',
            "    </frame>",
        ]
    lines += ["  </model>", "</sdf>", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Robotiq FT 300 and 2F-140
# ----------------------------------------------------------------------------------------------

#: FT 300 body (37.5 mm) plus its 4 mm coupling: the sensing frame is on the tool face, 41.5 mm
#: from the robot flange.
FT300_HEIGHT_M = 0.0415
FT300_RADIUS_M = 0.0375
FT300_MASS_KG = 0.3


def ft300_sdf() -> str:
    body = SdfLink(
        "body",
        FT300_MASS_KG,
        [Cylinder(FT300_RADIUS_M, FT300_HEIGHT_M, "z", (0.0, 0.0, FT300_HEIGHT_M / 2))],
        "dark",
    )
    frames = [
        SdfFrame("mount", "body", (0.0, 0.0, 0.0), comment="robot-side face (coupling), +z out"),
        SdfFrame(
            "ft_sensor",
            "body",
            (0.0, 0.0, FT300_HEIGHT_M),
            comment="sensing frame on the tool face, 41.5 mm from the flange; tools mount here",
        ),
    ]
    return sdf_model(
        "robotiq_ft300",
        "Robotiq FT 300 force-torque sensor with its coupling: 0.3 kg, 75 mm diameter.",
        [body],
        frames,
    )


#: 2F-140 with the fingers closed: distance from the mounting face to the finger-pad centre.
GRIPPER_TCP_DEPTH_M = 0.19
GRIPPER_MASS_KG = 1.0


def gripper_2f140_sdf() -> str:
    shapes: list[Shape] = [
        Cylinder(0.0375, 0.015, "z", (0.0, 0.0, 0.0075)),  # coupling
        Box((0.075, 0.11, 0.10), (0.0, 0.0, 0.065)),  # housing
        Box((0.06, 0.09, 0.055), (0.0, 0.0, 0.1425)),  # closed linkages
        Box((0.04, 0.05, 0.04), (0.0, 0.0, 0.19)),  # finger pads around the TCP
    ]
    frames = [
        SdfFrame("mount", "base", (0.0, 0.0, 0.0), comment="coupling face, +z along the tool"),
        SdfFrame(
            "tcp",
            "base",
            (0.0, 0.0, GRIPPER_TCP_DEPTH_M),
            comment="finger-pad centre: +z approach, +x along the held part, fingers close on ±y",
        ),
    ]
    return sdf_model(
        "robotiq_2f140",
        "Robotiq 2F-140 adaptive gripper, simplified with the fingers closed: about 1 kg.",
        [SdfLink("base", GRIPPER_MASS_KG, shapes, "dark")],
        frames,
    )


# ----------------------------------------------------------------------------------------------
# Cowl lip section
# ----------------------------------------------------------------------------------------------

LIP_ARC_RADIUS_M = 1.0
LIP_LENGTH_M = 0.5
LIP_SEGMENTS = 5
LIP_WIDTH_M = 0.12  # radial (horizontal when held)
LIP_HEIGHT_M = 0.08  # vertical when held
LIP_TOP_ABOVE_GRASP_M = 0.015
LIP_GRASP_S_M = 0.03
LIP_HANDLE_S_M = 0.47
LIP_MASS_KG = 6.0


def lip_centre_line(s_m: float) -> tuple[float, float, float]:
    """Point (x, y) and heading ψ of the lip centre line at arc length s (bends toward −y).

    x = R sin(s/R),  y = −R (1 − cos(s/R)),  ψ = −s/R.
    """
    phi = s_m / LIP_ARC_RADIUS_M
    return (
        LIP_ARC_RADIUS_M * math.sin(phi),
        -LIP_ARC_RADIUS_M * (1.0 - math.cos(phi)),
        -phi,
    )


def cowl_lip_sdf() -> str:
    seg = LIP_LENGTH_M / LIP_SEGMENTS
    z_c = LIP_TOP_ABOVE_GRASP_M - LIP_HEIGHT_M / 2
    shapes: list[Shape] = []
    for k in range(LIP_SEGMENTS):
        x, y, psi = lip_centre_line((k + 0.5) * seg)
        shapes.append(Box((seg, LIP_WIDTH_M, LIP_HEIGHT_M), (x, y, z_c), yaw_rad=psi))
    gx, gy, gpsi = lip_centre_line(LIP_GRASP_S_M)
    hx, hy, hpsi = lip_centre_line(LIP_HANDLE_S_M)
    frames = [
        SdfFrame(
            "grasp",
            "body",
            (gx, gy, 0.0),
            (math.pi, 0.0, gpsi),
            comment="robot side: welded to the gripper tcp (+z down into the part)",
        ),
        SdfFrame(
            "handle",
            "body",
            (hx, hy, 0.0),
            (0.0, 0.0, hpsi),
            comment="human side: far end of the section (+z up, +x along the centre line)",
        ),
    ]
    return sdf_model(
        "cowl_lip",
        "Engine cowl lip section: 0.5 m arc of radius 1 m, 0.12 x 0.08 m section, 6 kg.",
        [SdfLink("body", LIP_MASS_KG, shapes, "lip")],
        frames,
    )


# ----------------------------------------------------------------------------------------------
# Scene: table with the sections to pick, assembly fixture, floor
# ----------------------------------------------------------------------------------------------

#: Gripper pointing down, part along world +x: tcp rpy (π, 0, 0) in a world-parallel frame.
DOWN_RPY = (math.pi, 0.0, 0.0)

TABLE_SIZE_M = (0.70, 0.70, 0.04)
TABLE_TOP_Z_M = 0.75
TABLE_CENTRE_XY_M = (0.70, 0.67)  # in world, used by workcell.dmd.yaml
PICK_HEIGHT_ABOVE_TOP_M = 0.12
#: Pick TCP positions in world (x, y); the sections lie side by side, 0.18 m apart, all within
#: 1.02 m of the J1 axis so that the TCP can still be lifted 0.4 m with the gripper down.
PICK_XY_M = [(0.45, 0.55), (0.45, 0.73), (0.45, 0.91)]

FIXTURE_SIZE_M = (0.70, 0.70, 0.04)
FIXTURE_TOP_Z_M = 0.80
FIXTURE_CENTRE_XY_M = (0.70, -0.73)
CRADLE_HEIGHT_M = 0.05
PLACE_HEIGHT_ABOVE_CRADLE_M = 0.12
#: Place TCP positions (x, y): place_k is 1.40 m (horizontally) from pick_k.
PLACE_XY_M = [(0.45, -0.85), (0.45, -0.67), (0.45, -0.49)]


def _legs(size: tuple[float, float, float], top_z: float) -> list[Shape]:
    leg_h = top_z - size[2]
    out: list[Shape] = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            out.append(
                Box(
                    (0.05, 0.05, leg_h),
                    (sx * (size[0] / 2 - 0.05), sy * (size[1] / 2 - 0.05), leg_h / 2),
                )
            )
    return out


def table_sdf() -> str:
    cx, cy = TABLE_CENTRE_XY_M
    top = Box(TABLE_SIZE_M, (0.0, 0.0, TABLE_TOP_Z_M - TABLE_SIZE_M[2] / 2))
    z = TABLE_TOP_Z_M + PICK_HEIGHT_ABOVE_TOP_M
    frames = [
        SdfFrame(
            f"pick_{k + 1}",
            "top",
            (x - cx, y - cy, z),
            DOWN_RPY,
            comment=f"TCP pose to grasp section {k + 1} (gripper down, part along +x)",
        )
        for k, (x, y) in enumerate(PICK_XY_M)
    ]
    frames.insert(0, SdfFrame("origin", "top", (0, 0, 0), comment="floor under the table centre"))
    return sdf_model(
        "table",
        "Work table holding the three lip sections: 0.70 x 0.70 m top at 0.75 m. Origin on the "
        "floor under the centre of the top.",
        [
            SdfLink("top", 15.0, [top], "wood"),
            SdfLink("legs", 8.0, _legs(TABLE_SIZE_M, TABLE_TOP_Z_M), "grey"),
        ],
        frames,
        [("legs_weld", "top", "legs")],
    )


def fixture_sdf() -> str:
    cx, cy = FIXTURE_CENTRE_XY_M
    plate = Box(FIXTURE_SIZE_M, (0.0, 0.0, FIXTURE_TOP_Z_M - FIXTURE_SIZE_M[2] / 2))
    links = [
        SdfLink("stand", 20.0, [plate], "steel"),
        SdfLink("legs", 10.0, _legs(FIXTURE_SIZE_M, FIXTURE_TOP_Z_M), "grey"),
    ]
    joints = [("legs_weld", "stand", "legs")]
    frames = [SdfFrame("origin", "stand", (0, 0, 0), comment="floor under the plate centre")]
    z_cradle = FIXTURE_TOP_Z_M + CRADLE_HEIGHT_M / 2
    z_place = FIXTURE_TOP_Z_M + CRADLE_HEIGHT_M + PLACE_HEIGHT_ABOVE_CRADLE_M
    for k, (x, y) in enumerate(PLACE_XY_M):
        blocks: list[Shape] = []
        # Two saddles under the centre line of a placed section (arc length 0.10 and 0.40 m).
        for s in (0.10, 0.40):
            lx, ly, psi = lip_centre_line(s - LIP_GRASP_S_M)
            blocks.append(
                Box((0.04, 0.16, CRADLE_HEIGHT_M), (x - cx + lx, y - cy + ly, z_cradle), psi)
            )
        links.append(SdfLink(f"cradle_{k + 1}", 1.0, blocks, "green"))
        joints.append((f"cradle_{k + 1}_weld", "stand", f"cradle_{k + 1}"))
        frames.append(
            SdfFrame(
                f"place_{k + 1}",
                "stand",
                (x - cx, y - cy, z_place),
                DOWN_RPY,
                comment=f"TCP pose to release section {k + 1} above its cradle",
            )
        )
    return sdf_model(
        "fixture",
        "Assembly fixture: 0.70 x 0.70 m plate at 0.80 m with two 0.05 m saddles per section. "
        "Origin on the floor under the centre of the plate.",
        links,
        frames,
        joints,
    )


def floor_sdf() -> str:
    return sdf_model(
        "floor",
        "Floor: a 6 x 6 x 0.1 m slab whose top face is the plane z = 0 of its frame.",
        [SdfLink("ground", 1000.0, [Box((6.0, 6.0, 0.1), (0.0, 0.0, -0.05))], "floor")],
        [],
    )


GENERATED = {
    "crx25ia/crx25ia.urdf": crx25ia_urdf,
    "robotiq_ft300/robotiq_ft300.sdf": ft300_sdf,
    "robotiq_2f140/robotiq_2f140.sdf": gripper_2f140_sdf,
    "cowl_lip/cowl_lip.sdf": cowl_lip_sdf,
    "table/table.sdf": table_sdf,
    "fixture/fixture.sdf": fixture_sdf,
    "floor/floor.sdf": floor_sdf,
}


def stale_files() -> list[str]:
    """Relative paths of generated files whose content differs from this script's output."""
    return [
        rel
        for rel, make in GENERATED.items()
        if not (MODELS_DIR / rel).is_file() or (MODELS_DIR / rel).read_text() != make()
    ]


def main(argv: list[str]) -> int:
    if "--check" in argv:
        stale = stale_files()
        for rel in stale:
            print(f"out of date: models/{rel}")
        return 1 if stale else 0
    for rel, make in GENERATED.items():
        path = MODELS_DIR / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(make())
        print(f"wrote models/{rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
