"""A Drake-ready URDF of the Go2, generated from the *compiled* MuJoCo model of menagerie ``go2.xml``.

Why: pydrake 1.51's MJCF parser does not inherit joint axes through nested default classes, so the thigh
joints of ``go2.xml`` come out about z instead of y (see DESIGN.md, "Known trap"). Compiling with MuJoCo
first resolves every default, and the URDF written here spells out each joint axis, body pose, inertia
and collision geometry explicitly. ``tests/test_dataset_drake.py`` checks feet forward kinematics and the
mass matrix of Drake against MuJoCo.

What carries over: link masses, COM offsets and rotational inertias (principal axes as the inertial
origin's rotation); joint axes, limits, damping (``dof_damping``, 2 N m s/rad); armature (0.01 kg m^2)
as ``drake:rotor_inertia`` with gear ratio 1 (Drake adds it to the mass matrix diagonal, like MuJoCo);
motor torque limits as the joint effort. Collision primitives (spheres, boxes, cylinders); visual meshes
are dropped. What does not: MuJoCo's joint ``frictionloss`` (0.2 N m; Drake's URDF joints have no dry
friction) and MuJoCo's soft-contact parameters (Drake uses its own contact model, see
:mod:`stages.dataset.sim_drake`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from stages.robot import constants
from stages.robot.model import load_mj_model
from stages.robot.rotations import quat_to_matrix

#: Friction used for every robot collision geometry and the ground in Drake (Drake combines
#: mu = 2 mu1 mu2 / (mu1 + mu2), so equal values give exactly this).
FRICTION = 0.8


def _rpy_of(quat: np.ndarray) -> np.ndarray:
    """URDF rpy (fixed-axis x-y-z, i.e. R = Rz Ry Rx) of a (w, x, y, z) quaternion."""
    R = quat_to_matrix(np.asarray(quat, float))
    roll = np.arctan2(R[2, 1], R[2, 2])
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def _fmt(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in np.ravel(v))


def _origin(pos, quat) -> str:
    return f'<origin xyz="{_fmt(pos)}" rpy="{_fmt(_rpy_of(quat))}"/>'


def go2_urdf_text() -> str:
    """The URDF text (a function of the installed menagerie model only)."""
    m = load_mj_model("go2")
    name = lambda obj, i: mujoco.mj_id2name(m, obj, i)  # noqa: E731
    OBJ = mujoco.mjtObj
    GEOM = mujoco.mjtGeom
    torque = {}
    for a in range(m.nu):
        j = m.actuator_trnid[a, 0]
        torque[j] = float(m.actuator_ctrlrange[a, 1])
    lines = ['<?xml version="1.0"?>', '<robot name="go2" xmlns:drake="http://drake.mit.edu">']
    joints, transmissions = [], []
    for b in range(1, m.nbody):
        bname = name(OBJ.mjOBJ_BODY, b)
        lines.append(f'  <link name="{bname}">')
        lines.append("    <inertial>")
        lines.append(f"      {_origin(m.body_ipos[b], m.body_iquat[b])}")
        lines.append(f'      <mass value="{float(m.body_mass[b]):.12g}"/>')
        ix, iy, iz = m.body_inertia[b]
        lines.append(f'      <inertia ixx="{ix:.12g}" iyy="{iy:.12g}" izz="{iz:.12g}" ixy="0" ixz="0" iyz="0"/>')
        lines.append("    </inertial>")
        for g in range(m.ngeom):
            if m.geom_bodyid[g] != b or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
                continue
            t, size = m.geom_type[g], m.geom_size[g]
            if t == GEOM.mjGEOM_SPHERE:
                shape = f'<sphere radius="{size[0]:.12g}"/>'
            elif t == GEOM.mjGEOM_BOX:
                shape = f'<box size="{_fmt(2 * size[:3])}"/>'
            elif t == GEOM.mjGEOM_CYLINDER:
                shape = f'<cylinder radius="{size[0]:.12g}" length="{2 * size[1]:.12g}"/>'
            else:
                raise ValueError(f"go2.xml collision geom {g} has unsupported type {t}")
            gname = name(OBJ.mjOBJ_GEOM, g) or f"{bname}_collision_{g}"
            lines.append(f'    <collision name="{gname}">')
            lines.append(f"      {_origin(m.geom_pos[g], m.geom_quat[g])}")
            lines.append(f"      <geometry>{shape}</geometry>")
            lines.append("      <drake:proximity_properties>")
            lines.append(f'        <drake:mu_dynamic value="{FRICTION}"/><drake:mu_static value="{FRICTION}"/>')
            lines.append("      </drake:proximity_properties>")
            lines.append("    </collision>")
        lines.append("  </link>")
        jids = [j for j in range(m.njnt) if m.jnt_bodyid[j] == b]
        if not jids:
            continue
        (j,) = jids
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            continue  # the floating base: Drake makes the root link free
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"go2.xml joint {j} is not a hinge")
        if np.any(np.abs(m.jnt_pos[j]) > 1e-12):
            raise ValueError("go2.xml joint not at its body origin; the URDF writer assumes it is")
        jname = name(OBJ.mjOBJ_JOINT, j)
        parent = name(OBJ.mjOBJ_BODY, m.body_parentid[b])
        dof = m.jnt_dofadr[j]
        lo, hi = m.jnt_range[j]
        vel = constants.VELOCITY_LIMITS[constants.JOINT_NAMES.index(jname)]
        joints.append(
            f'  <joint name="{jname}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{bname}"/>\n'
            f"    {_origin(m.body_pos[b], m.body_quat[b])}\n"
            f'    <axis xyz="{_fmt(m.jnt_axis[j])}"/>\n'
            f'    <limit lower="{lo:.12g}" upper="{hi:.12g}" effort="{torque[j]:.12g}" velocity="{vel:.12g}"/>\n'
            f'    <dynamics damping="{float(m.dof_damping[dof]):.12g}"/>\n'
            "  </joint>"
        )
        transmissions.append(
            f'  <transmission name="{jname}_transmission">\n'
            "    <type>transmission_interface/SimpleTransmission</type>\n"
            f'    <joint name="{jname}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n'
            f'    <actuator name="{jname.replace("_joint", "_motor")}">\n'
            "      <mechanicalReduction>1</mechanicalReduction>\n"
            f'      <drake:rotor_inertia value="{float(m.dof_armature[dof]):.12g}"/>\n'
            '      <drake:gear_ratio value="1"/>\n'
            "    </actuator>\n"
            "  </transmission>"
        )
    lines += joints + transmissions + ["</robot>", ""]
    return "\n".join(lines)


def go2_urdf_path(cache_dir: str | Path | None = None) -> Path:
    """Write the URDF to a cache file (named by its content hash) and return the path."""
    text = go2_urdf_text()
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = Path(cache_dir or os.environ.get("GMMLOCO_CACHE") or Path(tempfile.gettempdir()) / "gmmloco-cache")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"go2-drake-{digest}.urdf"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(prefix=".go2-", suffix=".urdf", dir=folder)
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return path
