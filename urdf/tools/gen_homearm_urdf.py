#!/usr/bin/env python3
"""Writes urdf/robots/homearm.urdf, the seed paper's robot (Banerjee et al.).

The two arms are mirror images across the base's xz-plane; generating them from one
description keeps them so. Every number is explained in urdf/README.md.
Run: python3 urdf/tools/gen_homearm_urdf.py > urdf/robots/homearm.urdf
"""
import math

DEG = math.pi / 180.0
ARM_VEL = 120 * DEG  # paper, section III: unloaded joint speed

out = []


def emit(s=""):
    out.append(s)


def f(x):
    return f"{x:.12g}"


def vec(v):
    return " ".join(f(x) for x in v)


def cyl_inertia(m, r, h):
    ixx = m * (3 * r * r + h * h) / 12.0
    return (ixx, ixx, m * r * r / 2.0)


def box_inertia(m, x, y, z):
    return (m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0)


def inertial(m, com, diag):
    emit("    <inertial>")
    emit(f'      <origin xyz="{vec(com)}" rpy="0 0 0"/>')
    emit(f'      <mass value="{f(m)}"/>')
    emit(f'      <inertia ixx="{f(diag[0])}" ixy="0" ixz="0" iyy="{f(diag[1])}" iyz="0" izz="{f(diag[2])}"/>')
    emit("    </inertial>")


def geometry(kind, dims):
    if kind == "box":
        return f'<box size="{vec(dims)}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{f(dims[0])}" length="{f(dims[1])}"/>'
    if kind == "capsule":
        return f'<capsule radius="{f(dims[0])}" length="{f(dims[1])}"/>'
    if kind == "sphere":
        return f'<sphere radius="{f(dims[0])}"/>'
    raise ValueError(kind)


def link(name, mass=None, com=(0, 0, 0), diag=(0, 0, 0), shapes=(), material="grey"):
    emit(f'  <link name="{name}">')
    if mass is not None:
        inertial(mass, com, diag)
    for kind, dims, xyz, rpy in shapes:
        g = geometry(kind, dims)
        emit("    <visual>")
        emit(f'      <origin xyz="{vec(xyz)}" rpy="{vec(rpy)}"/>')
        emit(f"      <geometry>{g}</geometry>")
        emit(f'      <material name="{material}"/>')
        emit("    </visual>")
        emit("    <collision>")
        emit(f'      <origin xyz="{vec(xyz)}" rpy="{vec(rpy)}"/>')
        emit(f"      <geometry>{g}</geometry>")
        emit("    </collision>")
    emit("  </link>")


def joint(name, kind, parent, child, xyz, rpy=(0, 0, 0), axis=None, lower=None, upper=None,
          effort=None, velocity=None, mimic=None):
    emit(f'  <joint name="{name}" type="{kind}">')
    emit(f'    <parent link="{parent}"/>')
    emit(f'    <child link="{child}"/>')
    emit(f'    <origin xyz="{vec(xyz)}" rpy="{vec(rpy)}"/>')
    if axis is not None:
        emit(f'    <axis xyz="{vec(axis)}"/>')
    if lower is not None:
        emit(f'    <limit lower="{f(lower)}" upper="{f(upper)}" effort="{f(effort)}" velocity="{f(velocity)}"/>')
    if mimic is not None:
        emit(f'    <mimic joint="{mimic[0]}" multiplier="{f(mimic[1])}" offset="0"/>')
    emit("  </joint>")


def capsule_z(r, z0, z1):
    """A capsule whose end-sphere centres sit at z0 and z1 on the link's z axis."""
    return ("capsule", (r, abs(z1 - z0)), (0, 0, (z0 + z1) / 2), (0, 0, 0))


def arm(side):
    s = -1.0 if side == "right" else 1.0  # y sign of the side
    m = 1.0 if side == "right" else -1.0  # mirror sign for axes that flip under the xz reflection
    p = side
    # Shoulder roll (j1): lateral axis; positive swings the arm forward (flexion).
    joint(f"{p}_j1", "revolute", "torso_link", f"{p}_shoulder_link", (0, s * 0.17, 0.40),
          axis=(0, -1, 0), lower=-90 * DEG, upper=240 * DEG, effort=46.32, velocity=ARM_VEL)
    link(f"{p}_shoulder_link", 0.6, (0, s * 0.025, 0), cyl_inertia(0.6, 0.05, 0.05),
         [("sphere", (0.05,), (0, 0, 0), (0, 0, 0))])
    # Shoulder pitch (j2): positive abducts (lifts the arm sideways, away from the body).
    joint(f"{p}_j2", "revolute", f"{p}_shoulder_link", f"{p}_upper_arm_link", (0, s * 0.05, 0),
          axis=(-m, 0, 0), lower=-20 * DEG, upper=170 * DEG, effort=46.32, velocity=ARM_VEL)
    link(f"{p}_upper_arm_link", 0.5, (0, 0, -0.03), cyl_inertia(0.5, 0.05, 0.06),
         [("sphere", (0.05,), (0, 0, -0.01), (0, 0, 0))])
    # Upper-arm roll (j3): along the upper arm.
    joint(f"{p}_j3", "revolute", f"{p}_upper_arm_link", f"{p}_upper_arm_roll_link", (0, 0, -0.06),
          axis=(0, 0, m), lower=-165 * DEG, upper=165 * DEG, effort=33.33, velocity=ARM_VEL)
    link(f"{p}_upper_arm_roll_link", 1.1, (0, 0, -0.10), cyl_inertia(1.1, 0.04, 0.22),
         [capsule_z(0.04, -0.02, -0.14)])
    # Elbow pitch (j4): positive bends the forearm forward.
    joint(f"{p}_j4", "revolute", f"{p}_upper_arm_roll_link", f"{p}_elbow_link", (0, 0, -0.22),
          axis=(0, -1, 0), lower=-15 * DEG, upper=155 * DEG, effort=33.33, velocity=ARM_VEL)
    link(f"{p}_elbow_link", 0.3, (0, 0, -0.02), cyl_inertia(0.3, 0.04, 0.06),
         [("sphere", (0.045,), (0, 0, -0.01), (0, 0, 0))])
    # Forearm roll (j5): along the forearm.
    joint(f"{p}_j5", "revolute", f"{p}_elbow_link", f"{p}_forearm_link", (0, 0, -0.06),
          axis=(0, 0, m), lower=-165 * DEG, upper=165 * DEG, effort=9.04, velocity=ARM_VEL)
    link(f"{p}_forearm_link", 0.8, (0, 0, -0.09), cyl_inertia(0.8, 0.035, 0.20),
         [capsule_z(0.035, -0.02, -0.17)])
    # Wrist gimbal (j6 pitch, j7 yaw): two linear actuators, the hand moving in a 60 degree cone.
    joint(f"{p}_j6", "revolute", f"{p}_forearm_link", f"{p}_wrist_pitch_link", (0, 0, -0.20),
          axis=(0, -1, 0), lower=-30 * DEG, upper=30 * DEG, effort=8.0, velocity=ARM_VEL)
    link(f"{p}_wrist_pitch_link", 0.1, (0, 0, 0), cyl_inertia(0.1, 0.02, 0.03))
    joint(f"{p}_j7", "revolute", f"{p}_wrist_pitch_link", f"{p}_wrist_yaw_link", (0, 0, 0),
          axis=(m, 0, 0), lower=-30 * DEG, upper=30 * DEG, effort=8.0, velocity=ARM_VEL)
    link(f"{p}_wrist_yaw_link", 0.1, (0, 0, -0.02), cyl_inertia(0.1, 0.03, 0.04),
         [("sphere", (0.035,), (0, 0, -0.015), (0, 0, 0))])
    # The 30 degree wedge: the hand frame's z (approach, out of the palm) leans 30 degrees inward
    # from the forearm axis; x points forward at the zero configuration.
    joint(f"{p}_hand_wedge", "fixed", f"{p}_wrist_yaw_link", f"{p}_hand_link", (0, 0, -0.04),
          rpy=(-m * 150 * DEG, 0, 0))
    link(f"{p}_hand_link", 0.45, (0, 0, 0.05), box_inertia(0.45, 0.07, 0.09, 0.09),
         [("box", (0.07, 0.09, 0.09), (0, 0, 0.05), (0, 0, 0))])
    # Three underactuated fingers: finger a is the actuated closure joint, b and the thumb follow it
    # (mimic 1.0), each distal phalanx follows its proximal one (mimic 0.6). Positive closes.
    fingers = [("a", (0.025, 0.035), (1, 0, 0)), ("b", (-0.025, 0.035), (1, 0, 0)),
               ("thumb", (0.0, -0.035), (-1, 0, 0))]
    actuated = f"{p}_finger_a_proximal_joint"
    for name, (fx, fy), ax in fingers:
        prox = f"{p}_finger_{name}_proximal_joint"
        joint(prox, "revolute", f"{p}_hand_link", f"{p}_finger_{name}_proximal_link", (fx, fy, 0.095),
              axis=ax, lower=-0.6, upper=1.4, effort=2.0, velocity=2.0,
              mimic=None if prox == actuated else (actuated, 1.0))
        link(f"{p}_finger_{name}_proximal_link", 0.04, (0, 0, 0.025), cyl_inertia(0.04, 0.011, 0.05),
             [capsule_z(0.011, 0.005, 0.045)])
        joint(f"{p}_finger_{name}_distal_joint", "revolute", f"{p}_finger_{name}_proximal_link",
              f"{p}_finger_{name}_distal_link", (0, 0, 0.05), axis=ax, lower=-0.36, upper=0.84,
              effort=2.0, velocity=2.0, mimic=(actuated, 0.6))
        link(f"{p}_finger_{name}_distal_link", 0.03, (0, 0, 0.02), cyl_inertia(0.03, 0.01, 0.04),
             [capsule_z(0.01, 0.005, 0.035)])
    # Frames without geometry: the grasp point between the fingers, and the two range sensors
    # (each measuring along its own +z).
    joint(f"{p}_tool_joint", "fixed", f"{p}_hand_link", f"{p}_tool_link", (0, 0, 0.16))
    link(f"{p}_tool_link")
    joint(f"{p}_palm_range_joint", "fixed", f"{p}_hand_link", f"{p}_palm_range_link", (0, 0, 0.096))
    link(f"{p}_palm_range_link")
    joint(f"{p}_bottom_range_joint", "fixed", f"{p}_hand_link", f"{p}_bottom_range_link",
          (-0.036, 0, 0.05), rpy=(0, -90 * DEG, 0))
    link(f"{p}_bottom_range_link")


emit('<?xml version="1.0"?>')
emit("<!-- Generated by urdf/tools/gen_homearm_urdf.py; numbers explained in urdf/README.md. -->")
emit('<robot name="homearm">')
emit('  <material name="grey"><color rgba="0.6 0.6 0.62 1"/></material>')
link("base_link", 30.0, (0, 0, 0.2), cyl_inertia(30.0, 0.25, 0.35),
     [("cylinder", (0.25, 0.35), (0, 0, 0.175), (0, 0, 0)),
      ("cylinder", (0.09, 0.36), (0, 0, 0.52), (0, 0, 0))])
# Waist bend: pitch about y, positive bends the torso forward.
joint("waist_joint", "revolute", "base_link", "torso_link", (0, 0, 0.70), axis=(0, 1, 0),
      lower=-10 * DEG, upper=45 * DEG, effort=150.0, velocity=60 * DEG)
link("torso_link", 8.0, (0, 0, 0.22), box_inertia(8.0, 0.22, 0.30, 0.46),
     [("box", (0.22, 0.30, 0.46), (0, 0, 0.23), (0, 0, 0))])
# Neck tilt: pitch about y, positive looks down.
joint("neck_joint", "revolute", "torso_link", "head_link", (0, 0, 0.50), axis=(0, 1, 0),
      lower=-20 * DEG, upper=70 * DEG, effort=5.0, velocity=90 * DEG)
link("head_link", 1.2, (0.02, 0, 0.07), box_inertia(1.2, 0.14, 0.16, 0.12),
     [("box", (0.14, 0.16, 0.12), (0.02, 0, 0.07), (0, 0, 0))])
# Depth camera body frame (x forward, z up) and its optical frame (z forward, x right, y down).
joint("camera_joint", "fixed", "head_link", "camera_link", (0.09, 0, 0.07))
link("camera_link")
joint("camera_optical_joint", "fixed", "camera_link", "camera_optical_frame", (0, 0, 0),
      rpy=(-90 * DEG, 0, -90 * DEG))
link("camera_optical_frame")
arm("right")
arm("left")
emit("</robot>")
print("\n".join(out))
