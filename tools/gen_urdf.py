#!/usr/bin/env python3
"""Writes assets/<model>.urdf from the numbers of UR's DH article and ROS description (docs/ROBOT.md).

Run from the repository root: `python3 tools/gen_urdf.py`. The URDFs are committed; this script is
how they were made, so a change of a number is a change here plus a regeneration.

Frame conventions (checked by tests/kinematics.rs against the UR DH model):
- `base_link` is UR's controller base frame (ROS `base`/`base_link_inertia`), z up, so the chain's
  joint angles and flange pose equal the UR DH model exactly.
- joint origins are those of UR's ROS description; `tool0` coincides with `wrist_3_link`
  (via `flange`, as in the ROS description).
- Collision shapes are primitives (capsules, cylinders) sized to the real links. Lateral offsets of
  the tubes along the shoulder/elbow axes follow the ROS description's visual offsets.
"""
import math
import os

PI = math.pi

MODELS = {
    "ur3e": dict(
        dh=(0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
        mass=(1.98, 3.4445, 1.437, 0.871, 0.805, 0.261),
        com=((0, 0, -0.02), (-0.11355, 0, 0.1157), (-0.1632, 0, 0.0238), (0, -0.01, 0), (0, 0.01, 0), (0, 0, -0.02)),
        # cylinder approximations, diagonal (ixx=iyy, izz), frame rpy 0
        inertia=(
            (0.0080932, 0, 0, 0.0080932, 0, 0.005625),
            (0.0217285, 0, 0, 0.0217285, 0, 0.0096188),
            (0.0065446, 0, 0, 0.0065446, 0, 0.0035438),
            (0.002085, 0, 0, 0.002085, 0, 0.00225),
            (0.002085, 0, 0, 0.002085, 0, 0.00225),
            (0.00013627, 0, 0, 0.00013627, 0, 0.0001792),
        ),
        inertia_rpy=((0, 0, 0),) * 6,
        effort=(56, 56, 28, 12, 12, 12),
        speed_deg=(180, 180, 180, 360, 360, 360),
        # geometry: base radius, big-joint radius, upper tube radius, forearm tube radius,
        # wrist radius, upper-arm lateral offset, forearm lateral offset
        geom=dict(base_r=0.064, joint_r=0.046, upper_r=0.032, fore_r=0.028, wrist_r=0.032,
                  upper_off=0.120, fore_off=0.027),
    ),
    "ur7e": dict(
        dh=(0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
        mass=(3.761, 8.058, 2.846, 1.37, 1.3, 0.365),
        com=((0, -0.00193, -0.02561), (-0.2125, 0, 0.11336), (-0.2422, 0, 0.0265), (0, -0.01634, -0.0018), (0, 0.01634, -0.0018), (0, 0, -0.001159)),
        inertia=(
            (0.00700210, 0.00000073, -0.00001053, 0.00648091, 0.00049994, 0.00657286),
            (0.01505885, -0.00005400, 0.00000563, 0.33388086, -0.00000181, 0.33247207),
            (0.00399632, -0.00001365, 0.00137272, 0.07879254, -0.00000660, 0.07848510),
            (0.00165491, -0.00000282, -0.00000438, 0.00135962, 0.00010157, 0.00126279),
            (0.00135617, -0.00000274, 0.00000444, 0.00127827, -0.00005048, 0.00096614),
            (0.00018694, 0.00000006, -0.00000017, 0.00018908, -0.00000092, 0.00025756),
        ),
        inertia_rpy=((PI / 2, 0, 0), (0, 0, 0), (0, 0, 0), (PI / 2, 0, 0), (-PI / 2, 0, 0), (0, 0, 0)),
        effort=(150, 150, 150, 28, 28, 28),
        speed_deg=(180,) * 6,
        geom=dict(base_r=0.075, joint_r=0.060, upper_r=0.045, fore_r=0.038, wrist_r=0.045,
                  upper_off=0.138, fore_off=0.007),
    ),
    "ur10e": dict(
        dh=(0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
        mass=(7.369, 13.051, 3.989, 2.1, 1.98, 0.615),
        com=((0.021, -0.027, 0), (-0.2327, 0, 0.158), (-0.33155, 0, 0.068), (0, -0.018, 0.007), (0, 0.018, -0.007), (0, 0, -0.026)),
        inertia=(
            (0.03408, 0.00002, -0.00425, 0.03529, 0.00008, 0.02156),
            (0.02814, 0.00005, -0.01561, 0.77068, 0.00002, 0.76943),
            (0.01014, 0.00008, 0.00916, 0.30928, 0, 0.30646),
            (0.00296, -0.00001, 0, 0.00222, -0.00024, 0.00258),
            (0.00296, -0.00001, 0, 0.00222, -0.00024, 0.00258),
            (0.00040, 0, 0, 0.00041, 0, 0.00034),
        ),
        inertia_rpy=((PI / 2, 0, 0), (0, 0, 0), (0, 0, 0), (PI / 2, 0, 0), (-PI / 2, 0, 0), (0, 0, 0)),
        effort=(330, 330, 150, 56, 56, 56),
        speed_deg=(120, 120, 180, 180, 180, 180),
        geom=dict(base_r=0.095, joint_r=0.075, upper_r=0.060, fore_r=0.048, wrist_r=0.055,
                  upper_off=0.176, fore_off=0.0393),
    ),
}

JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
LINKS = ["shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"]


def f(x):
    s = f"{x:.12g}"
    return "0" if s in ("-0", "0") else s


def v3(v):
    return " ".join(f(x) for x in v)


def cyl(name, xyz, rpy, radius, length):
    return (f'    <collision name="{name}">\n      <origin xyz="{v3(xyz)}" rpy="{v3(rpy)}"/>\n'
            f'      <geometry><cylinder radius="{f(radius)}" length="{f(length)}"/></geometry>\n    </collision>\n')


def cap(name, xyz, rpy, radius, length):
    return (f'    <collision name="{name}">\n      <origin xyz="{v3(xyz)}" rpy="{v3(rpy)}"/>\n'
            f'      <geometry><capsule radius="{f(radius)}" length="{f(length)}"/></geometry>\n    </collision>\n')


def shapes(m):
    d1, a2, a3, d4, d5, d6 = m["dh"]
    g = m["geom"]
    jr, ur, fr, wr = g["joint_r"], g["upper_r"], g["fore_r"], g["wrist_r"]
    uo, fo = g["upper_off"], g["fore_off"]
    base_h = d1 - jr * 1.25
    s = {}
    s["base_link"] = cyl("base", (0, 0, base_h / 2), (0, 0, 0), g["base_r"], base_h)
    # shoulder: the pan housing around z, reaching from the base to just above the lift axis
    s["shoulder_link"] = cyl("shoulder_pan_housing", (0, 0, -jr * 0.25), (0, 0, 0), jr, 2.5 * jr)
    # upper arm: lift housing on the lift axis (link z), the tube along -x at the lateral offset,
    # and the elbow housing on the elbow axis
    s["upper_arm_link"] = (
        cyl("shoulder_lift_housing", (0, 0, uo), (0, 0, 0), jr, 2 * jr)
        + cap("upper_arm_tube", (a2 / 2, 0, uo), (0, PI / 2, 0), ur, abs(a2))
        + cyl("elbow_housing", (a2, 0, uo), (0, 0, 0), jr, 2 * jr)
    )
    # forearm: elbow housing on the elbow axis reaching back to the upper arm, the tube along -x,
    # and the wrist-1 end cap
    s["forearm_link"] = (
        cyl("elbow_housing", (0, 0, ((fo - 0.9 * jr) + (uo - jr)) / 2), (0, 0, 0), jr * 0.9, (uo - jr) - (fo - 0.9 * jr))
        + cap("forearm_tube", (a3 / 2, 0, fo), (0, PI / 2, 0), fr, abs(a3))
    )
    # wrist 1: housing around its axis (link z), spanning from the forearm tube to the wrist-2 housing
    w1_len = d4 - fo + wr
    s["wrist_1_link"] = cyl("wrist_1_housing", (0, 0, -(d4 - fo) / 2 + wr / 2), (0, 0, 0), wr, w1_len)
    # wrist 2: housing around its axis, from the wrist-1 housing to beyond the wrist-3 axis
    s["wrist_2_link"] = cyl("wrist_2_housing", (0, 0, wr - d5 / 2), (0, 0, 0), wr, d5)
    # wrist 3: from the wrist-2 housing to the flange face (tool0 at z = 0), slightly thinner
    w3_len = d6 - wr
    s["wrist_3_link"] = cyl("wrist_3_housing", (0, 0, -w3_len / 2), (0, 0, 0), wr * 0.85, w3_len)
    return s


def inertial(mass, com, rpy, I):
    ixx, ixy, ixz, iyy, iyz, izz = I
    return (f'    <inertial>\n      <origin xyz="{v3(com)}" rpy="{v3(rpy)}"/>\n      <mass value="{f(mass)}"/>\n'
            f'      <inertia ixx="{f(ixx)}" ixy="{f(ixy)}" ixz="{f(ixz)}" iyy="{f(iyy)}" iyz="{f(iyz)}" izz="{f(izz)}"/>\n'
            f'    </inertial>\n')


def urdf(name, m):
    d1, a2, a3, d4, d5, d6 = m["dh"]
    sh = shapes(m)
    origins = [
        ((0, 0, d1), (0, 0, 0)),
        ((0, 0, 0), (PI / 2, 0, 0)),
        ((a2, 0, 0), (0, 0, 0)),
        ((a3, 0, d4), (0, 0, 0)),
        ((0, -d5, 0), (PI / 2, 0, 0)),
        ((0, d6, 0), (PI / 2, PI, PI)),
    ]
    out = [f'<?xml version="1.0"?>\n<!-- Generated by tools/gen_urdf.py from the published UR numbers (docs/ROBOT.md); do not edit by hand. -->\n'
           f'<robot name="{name}">\n']
    out.append('  <link name="base_link">\n' + inertial(4.0, (0, 0, 0.03), (0, 0, 0), (0.00443333156, 0, 0, 0.00443333156, 0, 0.0072)) + sh["base_link"] + '  </link>\n')
    parent = "base_link"
    for i in range(6):
        lo, hi = (-PI, PI) if i == 2 else (-2 * PI, 2 * PI)
        vel = math.radians(m["speed_deg"][i])
        out.append(f'  <joint name="{JOINTS[i]}" type="revolute">\n    <parent link="{parent}"/>\n    <child link="{LINKS[i]}"/>\n'
                   f'    <origin xyz="{v3(origins[i][0])}" rpy="{v3(origins[i][1])}"/>\n    <axis xyz="0 0 1"/>\n'
                   f'    <limit lower="{f(lo)}" upper="{f(hi)}" effort="{f(m["effort"][i])}" velocity="{f(vel)}"/>\n'
                   f'    <dynamics damping="0" friction="0"/>\n  </joint>\n')
        out.append(f'  <link name="{LINKS[i]}">\n' + inertial(m["mass"][i], m["com"][i], m["inertia_rpy"][i], m["inertia"][i]) + sh[LINKS[i]] + '  </link>\n')
        parent = LINKS[i]
    out.append('  <joint name="wrist_3-flange" type="fixed">\n    <parent link="wrist_3_link"/>\n    <child link="flange"/>\n'
               f'    <origin xyz="0 0 0" rpy="0 {f(-PI / 2)} {f(-PI / 2)}"/>\n  </joint>\n  <link name="flange"/>\n')
    out.append('  <joint name="flange-tool0" type="fixed">\n    <parent link="flange"/>\n    <child link="tool0"/>\n'
               f'    <origin xyz="0 0 0" rpy="{f(PI / 2)} 0 {f(PI / 2)}"/>\n  </joint>\n  <link name="tool0"/>\n')
    out.append('</robot>\n')
    return "".join(out)


if __name__ == "__main__":
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "assets")
    os.makedirs(root, exist_ok=True)
    for name, m in MODELS.items():
        with open(os.path.join(root, f"{name}.urdf"), "w") as fh:
            fh.write(urdf(name, m))
        print("wrote", f"assets/{name}.urdf")
