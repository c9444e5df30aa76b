"""The arm in MuJoCo: a truth plant that shares no equation with `model.py`.

The rig is written from what can be measured on the bench (`RigGeometry`, config/rig_mujoco.yaml):
link lengths, bar masses and cross-sections, the elbow hardware, the end effector, a payload at a
position on link 2, the cables' stiffness, damping and slack, and the rotors' inertia, damping
and dry friction. MuJoCo computes the centres of mass and inertias from the shapes and integrates
its own multibody equations; nothing here is derived from model.py's base parameters.

What MuJoCo plays (docs/simulation.md, "MuJoCo truth"):

* two hinge links in the vertical plane (z axes, gravity along −y), a payload body on link 2;
* each rotor as a hinge of its own on the base, its inertia as `armature`, `damping` and
  `frictionloss` (dry friction as a constraint, made as stiff as the step allows: a time constant
  of 2.5 steps; it still creeps, much less than model.py's tanh);
* each cable as a fixed tendon θᵢ − qᵢ with `stiffness`, `damping` and a `springlength` dead
  band [−slack, slack] (MuJoCo damps the tendon inside the band as well; model.py does not);
* the motor torque on the rotor, the external torque τ_ext on the link (as in eq. (1), it opposes
  the motion: −τ_ext is applied), and a translating base as its acceleration (equivalence
  principle: gravity becomes g − a_base(t)).

`MujocoPlant` has model.Plant's interface (`x`, `reset`, `step`, `substeps`), so rig.Rig, cdam-sim's
scalar loop and plant_sim_node run it unchanged. Element names in the MJCF: the link hinges are
the joint names (`joint1`, `joint2`), their rotors `<joint>_rotor`, their cables `<joint>_cable`,
the payload body `payload`. The state x is model.Plant's: q₁, q₂, q̇₁, q̇₂, θ₁, θ₂, θ̇₁, θ̇₂.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from cdam_control.config import ConfigError, load_yaml, params_from_mapping, resolve
from cdam_control.model import PlantParams, effective_inertia
from cdam_control.rig import RigEffects
from cdam_control.rig_ranges import RIG_RANGES, Range, RigRanges, cable_damping
from cdam_control.scenarios import Scenario

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]
JOINTS = ("joint1", "joint2")
# model.py smooths dry friction over this velocity; the equivalent plant uses it.
COULOMB_VELOCITY = 0.01

_POSITIVE = ("l1", "l2", "gravity", "timestep")
_POSITIVE_PAIRS = ("link_mass", "link_section", "cable_stiffness", "rotor_inertia")
_NONNEGATIVE = ("tip_mass", "payload")
_NONNEGATIVE_PAIRS = ("elbow_mass", "cable_damping", "cable_slack", "rotor_damping", "rotor_friction")
_UPPER = {"l1": 5.0, "l2": 5.0, "link_mass": 50.0, "elbow_mass": 50.0, "tip_mass": 50.0, "payload": 50.0}


@dataclass(frozen=True)
class RigGeometry:
    """A rig as measured on the bench (SI units); config/rig_mujoco.yaml says what each one is."""

    l1: float
    l2: float
    link_mass: Pair
    link_section: Pair  # width in the arm's plane, thickness out of it [m]
    elbow_mass: Pair  # at the elbow: on link 1, on link 2 [kg]
    tip_mass: float
    payload: float
    payload_position: Pair  # in link 2's frame from joint 2: along, across [m]
    gravity: float
    cable_stiffness: Pair
    cable_damping: Pair
    cable_slack: Pair
    rotor_inertia: Pair
    rotor_damping: Pair
    rotor_friction: Pair
    timestep: float

    def __post_init__(self) -> None:
        def bad(name: str, rule: str) -> ConfigError:
            return ConfigError(f"rig geometry '{name}' must be {rule}, got {getattr(self, name)!r}")

        def number(v: Any) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        for name in _POSITIVE + _NONNEGATIVE:
            v = getattr(self, name)
            if not (number(v) and (v > 0 if name in _POSITIVE else v >= 0)):
                raise bad(name, "a positive number" if name in _POSITIVE else "a number >= 0")
        for name in _POSITIVE_PAIRS + _NONNEGATIVE_PAIRS + ("payload_position",):
            v = getattr(self, name)
            ok = isinstance(v, tuple) and len(v) == 2 and all(number(x) for x in v)
            if ok and name in _POSITIVE_PAIRS:
                ok = all(x > 0 for x in v)
            elif ok and name in _NONNEGATIVE_PAIRS:
                ok = all(x >= 0 for x in v)
            if not ok:
                rule = "> 0" if name in _POSITIVE_PAIRS else ">= 0" if name in _NONNEGATIVE_PAIRS else "finite"
                raise bad(name, f"a list of two numbers {rule}")
        for name, top in _UPPER.items():
            v = getattr(self, name)
            if any(x > top for x in (v if isinstance(v, tuple) else (v,))):
                raise bad(name, f"at most {top:g} (a bench-scale arm)")
        if any(s > 0.5 for s in self.cable_slack):
            raise bad("cable_slack", "at most 0.5 rad per joint")
        if self.timestep > 0.01:
            raise bad("timestep", "at most 0.01 s")

    @classmethod
    def from_mapping(cls, data: Any, source: str = "rig geometry") -> RigGeometry:
        """A rig from a mapping of its fields; ConfigError naming `source` and the field."""
        return params_from_mapping(cls, data, source)

    @classmethod
    def from_yaml(cls, path: str | Path = "rig_mujoco.yaml") -> RigGeometry:
        """A rig from a YAML file (default: the package's `rig_mujoco.yaml`)."""
        p, data = load_yaml(path)
        return cls.from_mapping(data, source=str(p))

    def as_mapping(self) -> dict[str, Any]:
        """The fields as a YAML-ready mapping (tuples as lists)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}

    def mjcf(self, joints: tuple[str, str] = JOINTS) -> str:
        """The MJCF of this rig: shapes and masses, from which MuJoCo computes the inertias."""
        j1, j2 = joints
        (m1, m2), (w, t) = self.link_mass, self.link_section
        px, py = self.payload_position

        def bar(name: str, length: float, mass: float) -> str:
            return (
                f'<geom name="{name}_bar" type="box" pos="{length / 2!r} 0 0" '
                f'size="{length / 2!r} {w / 2!r} {t / 2!r}" mass="{mass!r}"/>'
            )

        rotors = "\n".join(
            f'    <body name="{j}_rotor">\n'
            f'      <joint name="{j}_rotor" type="hinge" axis="0 0 1" armature="{self.rotor_inertia[i]!r}" '
            f'damping="{self.rotor_damping[i]!r}" frictionloss="{self.rotor_friction[i]!r}" '
            f'solreffriction="{2.5 * self.timestep!r} 1"/>\n'
            '      <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-15 1e-15 1e-15"/>\n'
            "    </body>"
            for i, j in enumerate(joints)
        )
        cables = "\n".join(
            f'    <fixed name="{j}_cable" stiffness="{self.cable_stiffness[i]!r}" damping="{self.cable_damping[i]!r}" '
            f'springlength="{-self.cable_slack[i]!r} {self.cable_slack[i]!r}">\n'
            f'      <joint joint="{j}_rotor" coef="1"/>\n      <joint joint="{j}" coef="-1"/>\n    </fixed>'
            for i, j in enumerate(joints)
        )
        return f"""<mujoco model="cdam_rig">
  <!-- written by cdam_control.mujoco_plant from a RigGeometry; edit freely -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{self.timestep!r}" integrator="RK4" gravity="0 {-self.gravity!r} 0"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="{j1}_link">
      <joint name="{j1}" type="hinge" axis="0 0 1"/>
      {bar(j1, self.l1, m1)}
      <geom name="elbow1" type="cylinder" pos="{self.l1!r} 0 0" size="0.012 0.004" mass="{self.elbow_mass[0]!r}"/>
      <body name="{j2}_link" pos="{self.l1!r} 0 0">
        <joint name="{j2}" type="hinge" axis="0 0 1"/>
        {bar(j2, self.l2, m2)}
        <geom name="elbow2" type="cylinder" pos="0 0 0" size="0.012 0.004" mass="{self.elbow_mass[1]!r}"/>
        <geom name="tip" type="sphere" pos="{self.l2!r} 0 0" size="0.008" mass="{self.tip_mass!r}"/>
        <site name="tip" pos="{self.l2!r} 0 0"/>
        <body name="payload" pos="{px!r} {py!r} 0">
          <geom name="payload" type="sphere" size="0.01" mass="{self.payload!r}"/>
        </body>
      </body>
    </body>
{rotors}
  </worldbody>
  <tendon>
{cables}
  </tendon>
</mujoco>
"""


def load_model(source: str | Path | RigGeometry, joints: tuple[str, str] = JOINTS) -> mujoco.MjModel:
    """A MuJoCo model from a geometry (RigGeometry or a .yaml of one) or an MJCF file (.xml),
    checked for the elements this package drives; a ConfigError names the file and the element."""
    if isinstance(source, RigGeometry):
        where, xml, path = "rig geometry", source.mjcf(joints), None
    else:
        path = resolve(source)
        where = str(path)
        if path.suffix in (".yaml", ".yml"):
            xml = RigGeometry.from_yaml(path).mjcf(joints)
        elif path.suffix == ".xml":
            xml = None
        else:
            raise ConfigError(f"{where}: a MuJoCo model file is an MJCF .xml or a rig geometry .yaml")
    try:
        if xml is None:
            assert path is not None
            if not path.is_file():
                raise ConfigError(f"{where}: cannot read (no such file)")
            model = mujoco.MjModel.from_xml_path(str(path))
        else:
            model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        first = str(exc).strip().splitlines()
        raise ConfigError(f"{where}: MuJoCo cannot load it: {' '.join(first[:2])}") from None
    check_model(model, where, joints)
    return model


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    return int(mujoco.mj_name2id(model, kind, name))


def check_model(model: mujoco.MjModel, where: str, joints: tuple[str, str] = JOINTS) -> None:
    """The hinges, rotors and cables of `joints` exist and are coupled as this package expects."""
    if int(model.nq) != int(model.nv):
        raise ConfigError(f"{where}: only hinge and slide joints are expected (nq {model.nq} != nv {model.nv})")
    for j in joints:
        for name in (j, f"{j}_rotor"):
            jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ConfigError(f"{where}: no joint named '{name}'")
            if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ConfigError(f"{where}: joint '{name}' must be a hinge")
        tid = _id(model, mujoco.mjtObj.mjOBJ_TENDON, f"{j}_cable")
        if tid < 0:
            raise ConfigError(f"{where}: no tendon named '{j}_cable' (the cable of '{j}')")
        adr, num = int(model.tendon_adr[tid]), int(model.tendon_num[tid])
        coupled = {}
        for w in range(adr, adr + num):
            if model.wrap_type[w] != mujoco.mjtWrap.mjWRAP_JOINT:
                raise ConfigError(f"{where}: tendon '{j}_cable' must be a fixed tendon")
            coupled[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.wrap_objid[w]))] = float(
                model.wrap_prm[w]
            )
        if coupled != {f"{j}_rotor": 1.0, j: -1.0}:
            raise ConfigError(
                f"{where}: tendon '{j}_cable' must couple '{j}_rotor' (coef 1) and '{j}' (coef -1), got {coupled}"
            )
        if model.tendon_stiffness[tid] <= 0:
            raise ConfigError(f"{where}: tendon '{j}_cable' needs a stiffness > 0")


class MujocoPlant:
    """The rig integrated by MuJoCo, with model.Plant's interface. `base_acceleration` (x, y in
    the arm's plane) [m/s²] at `base_frequency` [Hz] moves the base sinusoidally."""

    def __init__(
        self,
        source: str | Path | RigGeometry | mujoco.MjModel = "rig_mujoco.yaml",
        joints: tuple[str, str] = JOINTS,
        base_acceleration: Pair = (0.0, 0.0),
        base_frequency: float = 0.0,
    ) -> None:
        if isinstance(source, mujoco.MjModel):
            check_model(source, "MuJoCo model", joints)
            self.model = source
        else:
            self.model = load_model(source, joints)
        self.source = source if isinstance(source, (str, Path)) else "rig geometry"
        m = self.model
        if not all(math.isfinite(a) for a in (*base_acceleration, base_frequency)) or base_frequency < 0:
            raise ConfigError(f"base motion must be finite (frequency >= 0), got {base_acceleration}, {base_frequency}")
        self.data = mujoco.MjData(m)
        self.joints = joints
        jid = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in (*joints, *(f"{j}_rotor" for j in joints))]
        self._qpos = [int(m.jnt_qposadr[i]) for i in jid]
        self._dof = [int(m.jnt_dofadr[i]) for i in jid]
        self._cable = [_id(m, mujoco.mjtObj.mjOBJ_TENDON, f"{j}_cable") for j in joints]
        self._payload = _id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.max_timestep = float(m.opt.timestep)
        self._g = np.array(m.opt.gravity, dtype=float)
        self._base = (np.array([*base_acceleration, 0.0]), float(base_frequency))
        self.x = [0.0] * 8

    # --- what a scenario adds -----------------------------------------------------------
    def add(self, payload: float = 0.0, slack: Pair = (0.0, 0.0)) -> None:
        """Add a payload [kg] at the payload body's centre of mass (its origin if it has no mass)
        and widen each cable's dead band by `slack` [rad]: a scenario's additions, added to the
        file's, never put in their place."""
        if payload:
            if self._payload < 0:
                raise ConfigError(f"{self.source}: no body named 'payload' to carry a payload of {payload:g} kg")
            b = self._payload
            if self.model.body_mass[b] == 0.0:
                self.model.body_ipos[b] = 0.0  # a massless body's centre is its origin
            self.model.body_mass[b] += payload  # a point mass at the body's centre of mass
        for i, s in enumerate(slack):
            self.model.tendon_lengthspring[self._cable[i]] += (-s, s)

    # --- model.Plant's interface ----------------------------------------------------------
    def substeps(self, h: float) -> int:
        """MuJoCo steps per sample time `h`, none longer than `max_timestep`."""
        return max(1, math.ceil(h / self.max_timestep - 1e-9))

    def _read(self) -> list[float]:
        qp, qv = self.data.qpos, self.data.qvel
        a, d = self._qpos, self._dof
        self.x = [float(v) for v in (qp[a[0]], qp[a[1]], qv[d[0]], qv[d[1]], qp[a[2]], qp[a[3]], qv[d[2]], qv[d[3]])]
        return self.x

    def gravity(self, q1: float, q2: float) -> FloatArray:
        """The joint torques that hold the links still at q (MuJoCo's bias force at rest)."""
        d = mujoco.MjData(self.model)
        d.qpos[self._qpos[0]], d.qpos[self._qpos[1]] = q1, q2
        mujoco.mj_forward(self.model, d)
        return np.array([d.qfrc_bias[self._dof[0]], d.qfrc_bias[self._dof[1]]])

    def mass_matrix(self, q2: float) -> FloatArray:
        """The links' 2×2 block of MuJoCo's joint-space inertia at q₂ (rotor armature excluded)."""
        d = mujoco.MjData(self.model)
        d.qpos[self._qpos[1]] = q2
        mujoco.mj_forward(self.model, d)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, d, full)
        idx = self._dof[:2]
        return full[np.ix_(idx, idx)]

    def reset(self, q: Any, dq: Any = (0.0, 0.0), u: Any = None) -> None:
        """At q, moving at dq, the cables pre-deflected to carry u (default: gravity), as
        model.Plant.reset: the arm starts in static equilibrium."""
        mujoco.mj_resetData(self.model, self.data)
        hold = self.gravity(float(q[0]), float(q[1])) if u is None else np.asarray(u, dtype=float)
        for i in range(2):
            k = float(self.model.tendon_stiffness[self._cable[i]])
            s = float(self.model.tendon_lengthspring[self._cable[i]][1])
            t = float(hold[i]) / k
            theta = float(q[i]) + t + math.copysign(s, t) if t != 0.0 else float(q[i])
            self.data.qpos[self._qpos[i]] = float(q[i])
            self.data.qpos[self._qpos[2 + i]] = theta
            self.data.qvel[self._dof[i]] = self.data.qvel[self._dof[2 + i]] = float(dq[i])
        mujoco.mj_forward(self.model, self.data)
        self._read()

    def step(self, u: Any, tau_ext: Any = (0.0, 0.0), h: float = 1e-3, n_sub: int | None = None) -> list[float]:
        """Advance by h with the motor torque u and τ_ext held, in `substeps(h)` equal steps."""
        n = self.substeps(h) if n_sub is None else n_sub
        m, d = self.model, self.data
        m.opt.timestep = h / n
        f = d.qfrc_applied
        f[self._dof[2]], f[self._dof[3]] = float(u[0]), float(u[1])
        f[self._dof[0]], f[self._dof[1]] = -float(tau_ext[0]), -float(tau_ext[1])
        amp, freq = self._base
        for _ in range(n):
            if freq > 0.0:
                m.opt.gravity[:] = self._g - amp * math.sin(2.0 * math.pi * freq * d.time)
            mujoco.mj_step(m, d)
        return self._read()

    # --- the model.py plant nearest to this rig --------------------------------------------
    def equivalent_params(self) -> PlantParams:
        """model.py's parameters of this rig: exact when every centre of mass lies on its link's
        axis and the cables are taut (MuJoCo's tendon damping also acts inside the dead band,
        its dry friction is a constraint, model.py's a tanh over COULOMB_VELOCITY)."""
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)  # q = 0: every link along x
        link_bodies = [int(m.jnt_bodyid[_id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in self.joints]
        j2_anchor = d.xanchor[_id(m, mujoco.mjtObj.mjOBJ_JOINT, self.joints[1])]
        l1 = float(j2_anchor[0])
        parts = []
        for k, b in enumerate(link_bodies):
            inside = [i for i in range(m.nbody) if _in_subtree(m, i, b)]
            if k == 0:
                inside = [i for i in inside if not _in_subtree(m, i, link_bodies[1])]
            mass = float(sum(m.body_mass[i] for i in inside))
            com = sum(m.body_mass[i] * d.xipos[i] for i in inside) / mass
            izz = 0.0
            for i in inside:
                r = d.ximat[i].reshape(3, 3)
                izz += float(r[2] ** 2 @ m.body_inertia[i]) + float(m.body_mass[i]) * float(
                    np.sum((d.xipos[i][:2] - com[:2]) ** 2)
                )
            origin = 0.0 if k == 0 else l1
            parts.append((mass, float(com[0]) - origin, izz))
        tip = _id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
        (m1, lc1, i1), (m2, lc2, i2) = parts
        l2 = float(d.site_xpos[tip][0]) - l1 if tip >= 0 else 2.0 * lc2
        rotors = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{j}_rotor") for j in self.joints]

        def pair(values: Any) -> Pair:
            return (float(values[0]), float(values[1]))

        return PlantParams(
            m1=m1,
            m2=m2,
            l1=l1,
            l2=max(l2, lc2),
            lc1=lc1,
            lc2=lc2,
            i1=i1,
            i2=i2,
            g=float(-m.opt.gravity[1]),
            k_s=pair([m.tendon_stiffness[c] for c in self._cable]),
            k_d=pair([m.tendon_damping[c] for c in self._cable]),
            j_m=pair([m.dof_armature[m.jnt_dofadr[r]] for r in rotors]),
            d_m=pair([m.dof_damping[m.jnt_dofadr[r]] for r in rotors]),
            coulomb=pair([m.dof_frictionloss[m.jnt_dofadr[r]] for r in rotors]),
            coulomb_velocity=COULOMB_VELOCITY,
            slack=pair([m.tendon_lengthspring[c][1] for c in self._cable]),
        )


@dataclass(frozen=True)
class DrawnRig:
    """One rig of the independent family: its geometry and what it meets (rig effects)."""

    seed: int
    geometry: RigGeometry
    effects: RigEffects
    in_band: bool  # the periodic disturbance lies inside the bring-up excitation's band


def draw_rig(
    seed: int, base: RigGeometry | None = None, band: Pair | None = None, ranges: RigRanges = RIG_RANGES
) -> DrawnRig:
    """A rig drawn about `base` (the package's rig_mujoco.yaml) over the stated rig ranges
    (`ranges`, rig_ranges.RIG_RANGES: the same table as cdam-tune's rig family), with the
    experiment's sensing and actuation: a periodic disturbance torque (inside `band`, by default
    the table's, on even seeds; above it on odd ones) and random torque noise. The cable damping
    is drawn as the cable mode's damping ratio and converted with this rig's own stiffness,
    rotor inertia and link inertia (as MuJoCo computes it from the drawn shapes)."""
    g = base or RigGeometry.from_yaml()
    rng = np.random.default_rng(seed)
    r = ranges

    def per_joint(v: Pair, x: Range) -> Pair:
        return (v[0] * x.draw(rng), v[1] * x.draw(rng))

    def pair(x: Range) -> Pair:
        return (x.draw(rng), x.draw(rng))

    l2 = g.l2 * r.length.draw(rng)
    slack = pair(r.cable_slack)
    geometry = replace(
        g,
        l1=g.l1 * r.length.draw(rng),
        l2=l2,
        link_mass=per_joint(g.link_mass, r.mass),
        elbow_mass=per_joint(g.elbow_mass, r.mass),
        tip_mass=g.tip_mass * r.mass.draw(rng),
        payload=r.payload.draw(rng),
        payload_position=(l2, 0.0),
        cable_stiffness=pair(r.cable_stiffness),
        cable_slack=(math.radians(slack[0]), math.radians(slack[1])),
        rotor_inertia=per_joint(g.rotor_inertia, r.rotor_inertia),
        rotor_damping=per_joint(g.rotor_damping, r.rotor_damping),
        rotor_friction=per_joint(g.rotor_friction, r.rotor_friction),
    )
    zeta = pair(r.cable_damping_ratio)
    equivalent = MujocoPlant(geometry).equivalent_params()
    m_bar = effective_inertia(equivalent)
    damping = [
        cable_damping(zeta[i], geometry.cable_stiffness[i], equivalent.j_m[i], m_bar[i] - equivalent.j_m[i])
        for i in range(2)
    ]
    geometry = replace(geometry, cable_damping=(damping[0], damping[1]))
    in_band = seed % 2 == 0
    band_range = r.disturbance_in_band if in_band else r.disturbance_out_of_band
    if in_band and band is not None:
        band_range = replace(band_range, lo=band[0], hi=band[1])
    effects = RigEffects.experiment(r.disturbance_amplitude.draw(rng), band_range.draw(rng), r.torque_noise.draw(rng))
    return DrawnRig(seed, geometry, effects, in_band)


# A rig file with what it meets: (path, periodic disturbance [N m], its frequency [Hz], torque noise [N m]).
RigFile = tuple[str, float, float, float]


def chosen_rig(seed: int, rig: RigFile | None = None, delay: int | None = None) -> DrawnRig:
    """Rig `seed` of the drawn family (`draw_rig`), or the rig file of `rig` with its
    disturbance and noise (the seed then seeds only the noise); with a transport delay of
    `delay` periods where given, else the rig effects' own. What the benchmarks run."""
    if rig is None:
        drawn = draw_rig(seed)
    else:
        drawn = DrawnRig(seed, RigGeometry.from_yaml(rig[0]), RigEffects.experiment(*rig[1:]), True)
    if delay is not None:
        drawn = replace(drawn, effects=replace(drawn.effects, delay_samples=delay))
    return drawn


def for_scenario(source: str | Path | RigGeometry, scenario: Scenario) -> MujocoPlant:
    """The rig of `source` with `scenario`'s payload and slack added (as Scenario.plant adds them
    to a plant file's)."""
    plant = MujocoPlant(source)
    plant.add(scenario.payload, scenario.slack or (0.0, 0.0))
    return plant


def _in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0


def main(argv: list[str] | None = None) -> int:
    """Print the MJCF of a rig geometry file (default: the package's rig_mujoco.yaml)."""
    args = sys.argv[1:] if argv is None else argv
    try:
        geometry = RigGeometry.from_yaml(args[0] if args else "rig_mujoco.yaml")
        xml = geometry.mjcf()
        mujoco.MjModel.from_xml_string(xml)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(xml)
    return 0


if __name__ == "__main__":
    sys.exit(main())
