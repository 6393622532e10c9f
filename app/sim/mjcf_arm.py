"""MJCF of the UR5e (from the DH table), the RG6-like gripper and the wrist camera.

The body chain reproduces UR's standard DH exactly: body ``link{i}`` sits at DH frame i-1 and turns
about its own z axis (theta_i); its child is placed at Tz(d_i) Tx(a_i) Rx(alpha_i). The ``flange``
body is DH frame 6, so the flange site equals ``app.kinematics.forward(q)`` for every q.

Collision bits: world and objects (contype 1, conaffinity 1), arm links (2, 1), fingers (4, 1): the
arm and fingers touch the world and objects but never each other.
"""

from __future__ import annotations

import numpy as np

from app.kinematics import DH_A, DH_ALPHA, DH_D, JOINT_LIMITS_RAD

JOINT_NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
FINGER_JOINTS = ("finger_left", "finger_right")
GRIP_TENDON = "grip_width"
GRIP_ACTUATOR = "grip"
CAMERA_NAME = "wrist_cam"
MAX_HALF_OPENING_M = 0.08  # each finger travels 0-80 mm: 0-160 mm between the fingertips

# Per link (1..6): mass kg (UR5e ~20 kg with the 4 kg base), centre of mass in the link body, length m.
LINK_MASS_KG = (3.7, 8.4, 2.3, 1.2, 1.2, 0.25)
LINK_COM = ((0, 0, 0.14), (-0.2125, 0, 0.0), (-0.196, 0, 0.0), (0, 0, 0.06), (0, 0, 0.05), (0, 0, 0.07))
LINK_LENGTH_M = (0.16, 0.425, 0.392, 0.12, 0.1, 0.1)
# Reflected rotor inertia (harmonic drives): it makes a stiff servo stable at a 2 ms step.
ARMATURE = (1.0, 1.0, 0.5, 0.2, 0.2, 0.2)
JOINT_DAMPING = (2.0, 2.0, 1.0, 0.5, 0.5, 0.5)
# Position servo: torque = kp (q_target - q) - kv qdot, with gravity compensated on every link.
SERVO_KP = (12000.0, 12000.0, 8000.0, 2500.0, 2500.0, 2500.0)
SERVO_KV = (300.0, 300.0, 160.0, 45.0, 45.0, 45.0)
TORQUE_LIMIT_NM = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)

ARM_CONTACT = 'contype="2" conaffinity="1"'
# Fingertip pads: high friction with torsion (condim 4), stiff contacts so the width reads true.
FINGER_CONTACT = (
    'contype="4" conaffinity="1" condim="4" friction="1.2 0.02 0.0001" '
    'solref="0.004 1" solimp="0.95 0.99 0.0005"'
)
_GREY = 'rgba="0.72 0.74 0.78 1"'
_DARK = 'rgba="0.12 0.13 0.16 1"'


def vec_str(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _quat_rx(angle: float) -> str:
    return vec_str((np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0))


def _inertial(i: int) -> str:
    m, length = LINK_MASS_KG[i], LINK_LENGTH_M[i]
    radius = 0.05 if i < 3 else 0.04
    perp = m * (3 * radius**2 + length**2) / 12.0
    axial = m * radius**2 / 2.0
    # Links 2 and 3 lie along their body x axis, the others along z.
    diag = (axial, perp, perp) if i in (1, 2) else (perp, perp, axial)
    return f'<inertial pos="{vec_str(LINK_COM[i])}" mass="{m}" diaginertia="{vec_str(diag)}"/>'


def _link_geoms(i: int) -> str:
    d1, a2, a3 = DH_D[0], DH_A[1], DH_A[2]
    shapes = {
        0: [
            f'<geom type="cylinder" fromto="0 0 0.09 0 0 {d1}" size="0.06" {_GREY}/>',
            f'<geom type="cylinder" fromto="0 0.07 {d1} 0 -0.07 {d1}" size="0.062" {_DARK}/>',
        ],
        1: [
            f'<geom type="capsule" fromto="-0.06 0 0 {a2 + 0.06} 0 0" size="0.05" {_GREY}/>',
            f'<geom type="cylinder" fromto="{a2} 0 -0.06 {a2} 0 0.06" size="0.055" {_DARK}/>',
        ],
        2: [
            f'<geom type="capsule" fromto="-0.05 0 0 {a3 + 0.05} 0 0" size="0.04" {_GREY}/>',
            f'<geom type="cylinder" fromto="{a3} 0 -0.045 {a3} 0 0.045" size="0.045" {_DARK}/>',
        ],
        3: [f'<geom type="cylinder" fromto="0 0 0.0 0 0 {DH_D[3] + 0.04}" size="0.045" {_GREY}/>'],
        4: [f'<geom type="cylinder" fromto="0 0 -0.04 0 0 {DH_D[4] - 0.04}" size="0.045" {_DARK}/>'],
        5: [f'<geom type="cylinder" fromto="0 0 -0.04 0 0 {DH_D[5] - 0.005}" size="0.04" {_GREY}/>'],
    }
    return "\n".join(g.replace("<geom ", f"<geom {ARM_CONTACT} ") for g in shapes[i])


def arm_bodies(flange_children: str) -> str:
    """The base and the six links, with ``flange_children`` (gripper, camera, TCP) in the flange body."""
    opening = '<body name="base" pos="0 0 0">\n'
    opening += '<inertial pos="0 0 0.045" mass="4.0" diaginertia="0.01 0.01 0.01"/>\n'
    opening += f'<geom type="cylinder" fromto="0 0 0.002 0 0 0.09" size="0.075" {_DARK} '
    opening += 'contype="0" conaffinity="0"/>\n'
    xml, closing = opening, "</body>\n"
    pos, quat = "0 0 0", "1 0 0 0"
    for i in range(6):
        lo, hi = JOINT_LIMITS_RAD[i]
        xml += f'<body name="link{i + 1}" pos="{pos}" quat="{quat}" gravcomp="1">\n'
        xml += _inertial(i) + "\n"
        xml += (
            f'<joint name="{JOINT_NAMES[i]}" type="hinge" axis="0 0 1" range="{lo:.9g} {hi:.9g}" '
            f'armature="{ARMATURE[i]}" damping="{JOINT_DAMPING[i]}"/>\n'
        )
        xml += _link_geoms(i) + "\n"
        closing += "</body>\n"
        pos = vec_str((DH_A[i], 0.0, DH_D[i]))
        quat = _quat_rx(DH_ALPHA[i])
    xml += f'<body name="flange" pos="{pos}" quat="{quat}" gravcomp="1">\n'
    xml += '<site name="flange" pos="0 0 0" size="0.005" rgba="1 0 0 0"/>\n'
    xml += flange_children + "\n</body>\n"
    return xml + closing


def arm_actuators() -> str:
    lines = []
    for i, name in enumerate(JOINT_NAMES):
        kp, kv, tau = SERVO_KP[i], SERVO_KV[i], TORQUE_LIMIT_NM[i]
        lines.append(
            f'<general name="{name}" joint="{name}" gainprm="{kp}" biastype="affine" biasprm="0 {-kp} {-kv}" '
            f'forcerange="{-tau} {tau}" ctrllimited="false"/>'
        )
    return "\n".join(lines)


def gripper_body(tcp_offset_m: tuple[float, ...]) -> str:
    """RG6-like parallel gripper in the flange frame; the fingertip centre is at the TCP offset.

    The fingers slide along the flange x axis, one joint each (the half opening, m); a tendon sums them
    into the opening width and one force-limited position actuator drives it.
    """
    ox, oy, tcp_z = tcp_offset_m
    finger_len = 0.09
    palm_top, palm_bottom = 0.03, max(0.04, tcp_z - finger_len + 0.012)
    palm_half = (palm_bottom - palm_top) / 2
    finger_top = palm_bottom - 0.005
    bar_half_z = (tcp_z + 0.012 - finger_top) / 2
    pad = "0.006 0.011 0.014"
    fingers = ""
    for name, sign in (("finger_left", -1), ("finger_right", 1)):
        fingers += (
            f'<body name="{name}" pos="0 0 0" gravcomp="1">\n'
            f'<inertial pos="{sign * 0.01} 0 {tcp_z - 0.03}" mass="0.08" diaginertia="5e-5 5e-5 2e-5"/>\n'
            f'<joint name="{name}" type="slide" axis="{sign} 0 0" range="0 {MAX_HALF_OPENING_M}" '
            f'armature="0.05" damping="2"/>\n'
            f'<geom name="{name}_bar" type="box" size="0.005 0.012 {bar_half_z}" '
            f'pos="{sign * 0.017} 0 {finger_top + bar_half_z}" {_DARK} contype="0" conaffinity="0"/>\n'
            f'<geom name="{name}_pad" type="box" size="{pad}" pos="{sign * 0.006} 0 {tcp_z}" '
            f'rgba="0.2 0.2 0.22 1" {FINGER_CONTACT}/>\n'
            "</body>\n"
        )
    return (
        f'<body name="gripper" pos="{ox} {oy} 0" gravcomp="1">\n'
        '<inertial pos="0 0 0.07" mass="1.0" diaginertia="0.004 0.004 0.002"/>\n'
        f'<geom type="cylinder" fromto="0 0 0 0 0 {palm_top}" size="0.038" {_DARK} {ARM_CONTACT}/>\n'
        f'<geom type="box" size="0.045 0.03 {palm_half}" pos="0 0 {palm_top + palm_half}" {_GREY} '
        f"{ARM_CONTACT}/>\n"
        f"{fingers}"
        "</body>\n"
        f'<site name="tcp" pos="{vec_str(tcp_offset_m)}" size="0.004" rgba="0 1 0 0"/>\n'
    )


def gripper_extras(max_force_n: float) -> str:
    """Tendon, coupling and actuator of the gripper (the force limit is set per move at run time)."""
    return (
        f'<tendon><fixed name="{GRIP_TENDON}"><joint joint="finger_left" coef="1"/>'
        '<joint joint="finger_right" coef="1"/></fixed></tendon>\n'
        '<equality><joint joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0" '
        'solref="0.005 1"/></equality>\n'
        f'<actuator><general name="{GRIP_ACTUATOR}" tendon="{GRIP_TENDON}" gainprm="20000" biastype="affine" '
        f'biasprm="0 -20000 -150" ctrlrange="0 {2 * MAX_HALF_OPENING_M}" '
        f'forcerange="{-max_force_n} {max_force_n}"/></actuator>\n'
    )


def camera_body(mount_offset_m: tuple[float, ...], tilt_deg: float, fovy_deg: float) -> str:
    """The wrist camera in the flange frame, looking along the tool z axis tilted toward it.

    A MuJoCo camera looks along its -z axis with +y up in the image. The optical axis is the tool z
    axis turned by the tilt toward the tool axis (from the camera's side of it); image x is flange x.
    """
    off = np.asarray(mount_offset_m, dtype=float)
    side = np.array([0.0, off[1]]) if abs(off[1]) > 1e-9 else np.array([0.0, -1.0])
    toward = -np.sign(side[1])  # turn toward the tool axis: +y if the camera sits at -y
    t = np.radians(tilt_deg)
    view = np.array([0.0, toward * np.sin(t), np.cos(t)])  # optical axis, flange frame
    x_axis = np.array([1.0, 0.0, 0.0])
    y_axis = np.cross(-view, x_axis)
    return (
        f'<body name="camera_mount" pos="{vec_str(off)}" gravcomp="1">\n'
        f'<geom type="box" size="0.045 0.012 0.015" pos="0 0 -0.016" {_DARK} contype="0" conaffinity="0"/>\n'
        f'<camera name="{CAMERA_NAME}" pos="0 0 0" xyaxes="{vec_str(x_axis)} {vec_str(y_axis)}" '
        f'fovy="{fovy_deg:.6g}"/>\n'
        "</body>\n"
    )


def fovy_deg(hfov_deg: float, width_px: int, height_px: int) -> float:
    """Vertical field of view for square pixels: C920 hfov 55.8 deg at 640x480 gives ~43.3 deg."""
    half_h = np.tan(np.radians(hfov_deg) / 2) * height_px / width_px
    return float(np.degrees(2 * np.arctan(half_h)))
