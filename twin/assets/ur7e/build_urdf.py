"""Generate ``ur7e.urdf`` (arm + FT 300-S + probe holder + convex probe) from the tables below.

Run ``python -m twin.assets.ur7e.build_urdf`` after changing a number; tests check the committed file matches.
The derivation steps and sources are in README.md beside this file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

# Step 1 — standard DH of the UR7e (= UR5e), UR "Parameters for calculations of kinematics and dynamics".
DH_D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
DH_A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
DH_ALPHA = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]
# Step 2 — masses [kg] and centres of mass [m] in the DH frame of each link (same source).
MASSES = [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]
COMS = [[0, -0.02561, 0.00193], [0.2125, 0, 0.11336], [0.15, 0, 0.0265],
        [0, -0.0018, 0.01634], [0, 0.0018, 0.01634], [0, 0, -0.001159]]
# Step 3 — inertia tensors (ixx, ixy, ixz, iyy, iyz, izz) [kg m²] in the DH frame axes,
# Universal_Robots_ROS2_Description config/ur7e/physical_parameters.yaml (identical to ur5e).
INERTIAS = [
    (0.00700210, 0.00000073, -0.00001053, 0.00648091, 0.00049994, 0.00657286),
    (0.01505885, -0.00005400, 0.00000563, 0.33388086, -0.00000181, 0.33247207),
    (0.00399632, -0.00001365, 0.00137272, 0.07879254, -0.00000660, 0.07848510),
    (0.00165491, -0.00000282, -0.00000438, 0.00135962, 0.00010157, 0.00126279),
    (0.00135617, -0.00000274, 0.00000444, 0.00127827, -0.00005048, 0.00096614),
    (0.00018694, 0.00000006, -0.00000017, 0.00018908, -0.00000092, 0.00025756),
]
# Step 4 — limits from the UR7e datasheet: ±360° (elbow ±180° in practice), 180°/s, 150/150/150/28/28/28 N·m.
JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint"]
LINKS = ["base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
         "wrist_3_link"]
POS_LIMIT = [2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi]
VEL_LIMIT = math.pi
EFFORT = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
# Step 5 — tool stack on tool0 (lengths [m], masses [kg]).
FT_DIAMETER, FT_LENGTH, FT_MASS = 0.075, 0.0375, 0.300  # Robotiq FT 300-S: Ø75 × 37.5 mm, 300 g
HOLDER_LENGTH, HOLDER_MASS = 0.050, 0.120  # aluminium clamp plate and tube
PROBE_BODY_LENGTH, PROBE_MASS = 0.110, 0.200  # convex abdominal probe housing without cable
PROBE_RADIUS, PROBE_HALF_SECTOR, PROBE_WIDTH = 0.050, math.radians(36.5), 0.020
TIP_Z = FT_LENGTH + HOLDER_LENGTH + PROBE_BODY_LENGTH  # probe_tip along tool0 z


def _fmt(v) -> str:
    return " ".join(f"{x:.9g}" if abs(x) > 1e-15 else "0" for x in v)


def _rot_x(alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _inertial(mass, xyz, rpy, ixx, ixy, ixz, iyy, iyz, izz) -> str:
    return (f'    <inertial>\n      <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n      <mass value="{mass}"/>\n'
            f'      <inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>\n'
            f'    </inertial>\n')


def _cyl_inertia(m, r, h):
    ixx = m * (3 * r * r + h * h) / 12
    return ixx, 0, 0, ixx, 0, m * r * r / 2


def _box_inertia(m, x, y, z):
    return m * (y * y + z * z) / 12, 0, 0, m * (x * x + z * z) / 12, 0, m * (x * x + y * y) / 12


def _visual(geometry: str, xyz=(0, 0, 0), rpy=(0, 0, 0), material="ur_grey", collision=True) -> str:
    out = (f'    <visual>\n      <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n      <geometry>{geometry}</geometry>\n'
           f'      <material name="{material}"/>\n    </visual>\n')
    if collision:
        out += (f'    <collision>\n      <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n'
                f'      <geometry>{geometry}</geometry>\n    </collision>\n')
    return out


def _segment_visual(start: np.ndarray, end: np.ndarray, radius: float) -> str:
    """A cylinder from ``start`` to ``end`` (link frame) — the light visual of an arm segment."""
    v = end - start
    length = float(np.linalg.norm(v))
    if length < 1e-6:
        return ""
    z = v / length
    pitch = math.atan2(math.hypot(z[0], z[1]), z[2])
    yaw = math.atan2(z[1], z[0])
    return _visual(f'<cylinder radius="{radius}" length="{length:.6g}"/>', (start + end) / 2, (0, pitch, yaw))


# Frame-only links get a negligible inertial: PyBullet otherwise gives a link without one a mass of 1 kg.
_FRAME_INERTIAL = _inertial(1e-5, (0, 0, 0), (0, 0, 0), 1e-9, 0, 0, 1e-9, 0, 1e-9)


def probe_head_obj(n_arc: int = 10, height: float = 0.045) -> str:
    """OBJ text of the probe head: the face arc (frame at the face centre) extruded over the elevation width."""
    import math as m

    half = PROBE_WIDTH / 2 + 0.002
    profile = [(PROBE_RADIUS * m.sin(t), PROBE_RADIUS * m.cos(t) - PROBE_RADIUS)
               for t in [-PROBE_HALF_SECTOR + 2 * PROBE_HALF_SECTOR * i / n_arc for i in range(n_arc + 1)]]
    top = -height
    profile += [(profile[-1][0] * 0.6, top), (profile[0][0] * 0.6, top)]
    lines = ["# probe head generated by build_urdf.py"]
    for y in (-half, half):
        lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, z in profile]
    k = len(profile)
    faces = []
    for i in range(k):  # side walls
        j = (i + 1) % k
        faces += [(i, j, k + j), (i, k + j, k + i)]
    for i in range(1, k - 1):  # the two end caps (fans)
        faces += [(0, i + 1, i), (k, k + i, k + i + 1)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _frame_link(name: str) -> str:
    return f'  <link name="{name}">\n{_FRAME_INERTIAL}  </link>\n'


def build() -> str:
    """Return the URDF text: the header and materials, the arm (steps 1-4 of README.md), the tool stack (step 5)."""
    return "".join([*_header(), *_arm(), *_tool_stack(), '</robot>\n'])


def _header() -> list[str]:
    """The XML declaration, the robot element's opening and the materials."""
    return ['<?xml version="1.0"?>\n<!-- Generated by twin/assets/ur7e/build_urdf.py; see README.md -->\n'
             '<robot name="ur7e_ultrasound">\n',
             '  <material name="ur_grey"><color rgba="0.62 0.65 0.68 1"/></material>\n'
             '  <material name="ur_blue"><color rgba="0.25 0.45 0.75 1"/></material>\n'
             '  <material name="ft_black"><color rgba="0.12 0.12 0.13 1"/></material>\n'
             '  <material name="probe_white"><color rgba="0.92 0.92 0.90 1"/></material>\n']


def _arm() -> list[str]:
    """base_link, the six links and revolute joints from the DH table, and tool0 (the flange)."""
    parts = []
    # base_link: the UR mounting flange and base housing (4 kg, ROS description).
    parts.append('  <link name="base_link">\n' + _inertial(4.0, (0, 0, 0.03), (0, 0, 0), *_cyl_inertia(4.0, 0.075, 0.06))
                 + _visual('<cylinder radius="0.075" length="0.09"/>', (0, 0, 0.045), material="ur_grey")
                 + '  </link>\n')
    radii = [0.06, 0.055, 0.045, 0.04, 0.04, 0.035]
    for i in range(6):
        # Link i+1's frame is DH frame i rotated by q_{i+1} about its z (before d, a, α of joint i+1),
        # so joint i+1's origin carries joint i's fixed DH transform.
        R_link_dh = _rot_x(DH_ALPHA[i])
        p_link_dh = np.array([DH_A[i], 0.0, DH_D[i]])
        com = p_link_dh + R_link_dh @ np.array(COMS[i], dtype=float)
        name = LINKS[i + 1]
        body = _inertial(MASSES[i], com, (DH_ALPHA[i], 0, 0), *INERTIAS[i])
        # visuals: a joint housing on the axis and a segment to the next joint
        body += _visual(f'<cylinder radius="{radii[i]}" length="{2.1 * radii[i]:.4g}"/>', (0, 0, 0),
                        material="ur_blue" if i % 2 else "ur_grey", collision=False)
        body += _segment_visual(np.zeros(3), np.array([DH_A[i], 0, 0]), radii[i] * 0.8)
        body += _segment_visual(np.array([DH_A[i], 0, 0]), p_link_dh, radii[i] * 0.8)
        parts.append(f'  <link name="{name}">\n{body}  </link>\n')
        if i == 0:
            origin_xyz, origin_rpy = (0, 0, 0), (0, 0, 0)
        else:
            origin_xyz, origin_rpy = (DH_A[i - 1], 0, DH_D[i - 1]), (DH_ALPHA[i - 1], 0, 0)
        parts.append(f'  <joint name="{JOINTS[i]}" type="revolute">\n    <parent link="{LINKS[i]}"/>\n'
                     f'    <child link="{name}"/>\n    <origin xyz="{_fmt(origin_xyz)}" rpy="{_fmt(origin_rpy)}"/>\n'
                     f'    <axis xyz="0 0 1"/>\n    <limit lower="{-POS_LIMIT[i]:.9g}" upper="{POS_LIMIT[i]:.9g}" '
                     f'velocity="{VEL_LIMIT:.9g}" effort="{EFFORT[i]}"/>\n    <dynamics damping="0.0" friction="0.0"/>\n'
                     f'  </joint>\n')
    # tool0 = DH flange: joint 6's fixed transform (d6 along z, α6 = 0).
    parts.append(_frame_link("tool0") + '  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">\n'
                 f'    <parent link="wrist_3_link"/>\n    <child link="tool0"/>\n'
                 f'    <origin xyz="0 0 {DH_D[5]}" rpy="0 0 0"/>\n  </joint>\n')
    return parts


def _tool_stack() -> list[str]:
    """Step 5: the F/T sensor, the probe holder (with the wrist camera's bracket), the probe, probe_tip and the
    wrist camera's frame."""
    parts = []
    # Step 5 — the tool stack. ft_sensor_body is the sensor housing; ft_sensor its measuring frame.
    ft = _inertial(FT_MASS, (0, 0, FT_LENGTH / 2), (0, 0, 0), *_cyl_inertia(FT_MASS, FT_DIAMETER / 2, FT_LENGTH))
    ft += _visual(f'<cylinder radius="{FT_DIAMETER / 2}" length="{FT_LENGTH}"/>', (0, 0, FT_LENGTH / 2), material="ft_black")
    parts.append(f'  <link name="ft_sensor_body">\n{ft}  </link>\n  <joint name="tool0-ft_sensor_body" type="fixed">\n'
                 '    <parent link="tool0"/>\n    <child link="ft_sensor_body"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
                 '  </joint>\n')
    # The measured wrench is that of everything beyond the sensor's tool-side face.
    holder = _inertial(HOLDER_MASS, (0, 0, HOLDER_LENGTH / 2), (0, 0, 0), *_box_inertia(HOLDER_MASS, 0.05, 0.05, HOLDER_LENGTH))
    holder += _visual(f'<cylinder radius="0.03" length="{HOLDER_LENGTH}"/>', (0, 0, HOLDER_LENGTH / 2))
    holder += _visual('<box size="0.012 0.06 0.012"/>', (0, -0.055, 0.0), collision=False)  # wrist-camera arm
    holder += _visual('<box size="0.09 0.025 0.025"/>', (0, -0.085, -0.014), material="ft_black",
                      collision=False)  # the RealSense D435 body (90 × 25 × 25 mm)
    parts.append(f'  <link name="ft_sensor">\n{holder}  </link>\n  <joint name="ft_sensor_joint" type="fixed">\n'
                 '    <parent link="ft_sensor_body"/>\n    <child link="ft_sensor"/>\n'
                 f'    <origin xyz="0 0 {FT_LENGTH}" rpy="0 0 0"/>\n  </joint>\n')
    probe = _inertial(PROBE_MASS, (0, 0, PROBE_BODY_LENGTH * 0.45), (0, 0, 0), *_box_inertia(PROBE_MASS, 0.06, 0.025, PROBE_BODY_LENGTH))
    probe += _visual(f'<box size="0.034 0.026 {PROBE_BODY_LENGTH * 0.6:.4g}"/>', (0, 0, PROBE_BODY_LENGTH * 0.3), material="probe_white")
    # the head: the convex face extruded across the elevation (a light OBJ written beside the URDF)
    probe += _visual('<mesh filename="probe_head.obj"/>', (0, 0, PROBE_BODY_LENGTH), material="probe_white",
                     collision=False)
    parts.append(f'  <link name="probe">\n{probe}  </link>\n  <joint name="probe_holder-probe" type="fixed">\n'
                 '    <parent link="ft_sensor"/>\n    <child link="probe"/>\n'
                 f'    <origin xyz="0 0 {HOLDER_LENGTH}" rpy="0 0 0"/>\n  </joint>\n')
    parts.append(_frame_link("probe_tip") + '  <joint name="probe-probe_tip" type="fixed">\n    <parent link="probe"/>\n'
                 f'    <child link="probe_tip"/>\n    <origin xyz="0 0 {PROBE_BODY_LENGTH}" rpy="0 0 0"/>\n  </joint>\n')
    # wrist camera on the holder bracket, looking at the probe tip (optical frame: z forward, x right, y down)
    cam_xyz = np.array([0.0, -0.085, 0.0])
    tip = np.array([0.0, 0.0, HOLDER_LENGTH + PROBE_BODY_LENGTH])
    tilt = math.atan2(tip[1] - cam_xyz[1], tip[2] - cam_xyz[2])
    parts.append(_frame_link("wrist_camera") + '  <joint name="ft_sensor-wrist_camera" type="fixed">\n'
                 '    <parent link="ft_sensor"/>\n    <child link="wrist_camera"/>\n'
                 f'    <origin xyz="{_fmt(cam_xyz)}" rpy="{-tilt:.9g} 0 0"/>\n  </joint>\n')
    return parts


URDF_PATH = Path(__file__).with_name("ur7e.urdf")

if __name__ == "__main__":
    URDF_PATH.write_text(build())
    URDF_PATH.with_name("probe_head.obj").write_text(probe_head_obj())
    print(f"wrote {URDF_PATH.name}")
