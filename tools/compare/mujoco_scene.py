"""The `calm bench sim` scene as a MuJoCo model: the arm from the project's URDF (the same
inertials, joint frames and primitive collision shapes), the table slab and the box of a calm
TOML config, the same collision pairs, joint armature, implicit PD damping and 120 Hz step.

Used by `bench_mujoco.py`; `python3 mujoco_scene.py CONFIG > scene.xml` prints the MJCF.
"""

import math
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def rpy_to_quat(r, p, y):
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) as MuJoCo's w x y z quaternion."""
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def fmt(v):
    return " ".join(f"{x:.9g}" for x in v)


def origin(el):
    o = el.find("origin") if el is not None else None
    if o is None:
        return (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    xyz = [float(x) for x in o.get("xyz", "0 0 0").split()]
    rpy = [float(x) for x in o.get("rpy", "0 0 0").split()]
    return xyz, rpy_to_quat(*rpy)


# Collision bits (MuJoCo collides a pair when contype of one & conaffinity of the other):
# the arm touches the box and the table, the base only the box, the arm never itself.
ARM, BASE, TABLE = 2, 4, 8


def geom_xml(col, contype, friction):
    xyz, quat = origin(col)
    g = col.find("geometry")[0]
    if g.tag == "cylinder":
        size = (float(g.get("radius")), float(g.get("length")) / 2)
    elif g.tag == "capsule":
        size = (float(g.get("radius")), float(g.get("length")) / 2)
    elif g.tag == "sphere":
        size = (float(g.get("radius")),)
    elif g.tag == "box":
        size = tuple(float(x) / 2 for x in g.get("size").split())
    else:
        raise ValueError(f"unsupported collision geometry {g.tag}")
    return (
        f'<geom type="{g.tag}" size="{fmt(size)}" pos="{fmt(xyz)}" quat="{fmt(quat)}" '
        f'contype="{contype}" conaffinity="0" friction="{friction} 0.005 0.0001" '
        f'mass="0" group="1"/>'
    )


def rpy_matrix(r, p, y):
    """URDF roll-pitch-yaw as a rotation matrix, Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def inertial_xml(link):
    """The URDF inertial, its tensor turned into the link frame (MuJoCo takes a full tensor only
    without an orientation)."""
    ine = link.find("inertial")
    o = ine.find("origin")
    xyz = [float(x) for x in o.get("xyz", "0 0 0").split()] if o is not None else [0.0] * 3
    rpy = [float(x) for x in o.get("rpy", "0 0 0").split()] if o is not None else [0.0] * 3
    m = float(ine.find("mass").get("value"))
    i = ine.find("inertia")
    g = lambda k: float(i.get(k))
    t = [[g("ixx"), g("ixy"), g("ixz")], [g("ixy"), g("iyy"), g("iyz")], [g("ixz"), g("iyz"), g("izz")]]
    r = rpy_matrix(*rpy)
    # R I Rᵀ
    ri = [[sum(r[a][k] * t[k][b] for k in range(3)) for b in range(3)] for a in range(3)]
    w = [[sum(ri[a][k] * r[b][k] for k in range(3)) for b in range(3)] for a in range(3)]
    full = [w[0][0], w[1][1], w[2][2], w[0][1], w[0][2], w[1][2]]
    return f'<inertial pos="{fmt(xyz)}" mass="{m:.9g}" fullinertia="{fmt(full)}"/>'


def scene_xml(cfg):
    sim, scene = cfg["sim"], cfg["scene"]
    urdf = ET.parse(ROOT / "assets" / f"{cfg['robot']['model']}.urdf").getroot()
    links = {l.get("name"): l for l in urdf.findall("link")}
    # The revolute chain; the fixed flange/tool frames carry neither mass nor shape.
    joints = [j for j in urdf.findall("joint") if j.get("type") == "revolute"]
    link_friction = scene["box_link_friction"]
    table_friction = scene["box_table_friction"]

    # The chain base_link -> ... -> wrist_3, nested bodies.
    def body(link_name, depth):
        link = links[link_name]
        child = next(
            (j for j in joints
             if j.find("parent").get("link") == link_name and j.get("type") == "revolute"),
            None,
        )
        parts = [inertial_xml(link)] if depth > 0 else []
        contype = BASE if depth == 0 else ARM
        parts += [geom_xml(c, contype, link_friction) for c in link.findall("collision")]
        if child is not None:
            k = joints.index(child)
            xyz, quat = origin(child)
            axis = child.find("axis").get("xyz")
            damping = sim["kd"][k] + sim["joint_damping"][k]
            inner = body(child.find("child").get("link"), depth + 1)
            parts.append(
                f'<body name="{child.find("child").get("link")}" pos="{fmt(xyz)}" quat="{fmt(quat)}">'
                f'<joint name="{child.get("name")}" type="hinge" axis="{axis}" limited="false" '
                f'armature="{sim["armature"][k]}" damping="{damping}"/>{inner}</body>'
            )
        return "".join(parts)

    mx, my, mz = cfg["robot"]["mount_xyz"]
    mquat = rpy_to_quat(*cfg["robot"]["mount_rpy"])
    arm = f'<body name="base_link" pos="{fmt((mx, my, mz))}" quat="{fmt(mquat)}">{body("base_link", 0)}</body>'

    # Position servos: force kp·(ctrl − q), clamped to the torque limit; the PD's −kd·q̇ is the
    # joint damping above, integrated implicitly (as in rapier).
    acts = "".join(
        f'<general joint="{j.get("name")}" gainprm="{sim["kp"][k]}" biastype="affine" biasprm="0 {-sim["kp"][k]} 0" '
        f'forcelimited="true" forcerange="{-sim["torque_limit"][k]} {sim["torque_limit"][k]}"/>'
        for k, j in enumerate(joints)
    )
    tx, ty = scene["table_center_xy"]
    tsx, tsy, tsz = scene["table_size"]
    bx, by, bz = scene["box_size"]
    bxy = scene["box_xy"]
    byaw = scene["box_yaw"]
    dt = 1.0 / sim["physics_hz"] / sim["pd_updates"]
    return f"""<mujoco model="calm-bench-sim">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt:.9g}" gravity="0 0 -9.81" integrator="implicitfast"/>
  <worldbody>
    <body name="table" pos="{tx} {ty} {-tsz / 2}" euler="{scene['table_tilt']} 0 0">
      <geom type="box" size="{tsx / 2} {tsy / 2} {tsz / 2}" contype="{TABLE}" conaffinity="{ARM}"
            friction="{table_friction} 0.005 0.0001"/>
    </body>
    {arm}
    <body name="box" pos="{bxy[0]} {bxy[1]} {bz / 2 + 1e-4}" euler="0 0 {byaw}">
      <freejoint/>
      <geom type="box" size="{bx / 2} {by / 2} {bz / 2}" mass="{scene['box_mass']}"
            contype="0" conaffinity="{ARM | BASE | TABLE}" friction="{table_friction} 0.005 0.0001"/>
    </body>
  </worldbody>
  <actuator>{acts}</actuator>
</mujoco>
"""


def load_config(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


if __name__ == "__main__":
    print(scene_xml(load_config(sys.argv[1] if len(sys.argv) > 1 else ROOT / "configs/quick.toml")))
