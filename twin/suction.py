"""Vacuum suction on the single bellows cup: when a seal forms, how much it holds, when it lets go.

Seal rule: the cup touches a box (a MuJoCo contact between the cup geom and the box geom), the face
under the cup is near-normal to the cup axis (tilt <= max_tilt) and the whole cup lip lies on that face
at least edge_margin from its edges; otherwise air leaks in and no vacuum builds. A seal turns on the
weld equality cup<-box with the box's measured pose in the cup frame (no snapping).

Hold limit: the weld's wrench on the box, taken at the cup centre and split into pull along the cup
axis, shear and peel moment, is compared with what the vacuum holds:
  pull  <= F = pi r^2 dp eta,   shear <= mu N,   peel <= N r / 2,   N = F + compression
(r: cup radius, dp: vacuum, eta: effective sealed fraction on porous board, mu: lip friction;
peel: the pressure resultant shifts at most half a radius before the lip lifts; a box pushed into
the cup, e.g. resting on its support, presses the lip by that much more). The combined load
sum(load_i / limit_i), low-passed with filter_tau, above 1 releases the box: a slip or drop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class VacuumSpec:
    """Cup and vacuum constants with sources.

    cup_radius: [m] dia 50 mm bellows cup (assets/gripper/suction.xml).
    vacuum: [Pa] 60 kPa below ambient, an inline ejector at 4-5 bar supply on a leak-tight part
      (ejector catalogues give 60-85 %); porous board is handled by `efficiency`.
    efficiency: sealed-area fraction on corrugated board, 0.6 (vacuum-gripper design guides apply
      a 1.5-2x safety factor for porous cardboard; 0.6 sits in that band). Estimate.
    friction: lip-on-cardboard friction 0.5 (design-guide value for dry surfaces).
    max_tilt: [rad] 15 deg, the angle compensation of a 1.5-fold bellows cup (catalogue class).
    edge_margin: [m] 2 mm of face beyond the lip; contact_tol: [m] lip-to-face gap still counted as on it.
    filter_tau: [s] low-pass of the load ratio (vacuum decay through a leak takes ~10 ms).
    """

    cup_radius: float = 0.025
    vacuum: float = 60e3
    efficiency: float = 0.6
    friction: float = 0.5
    max_tilt: float = float(np.deg2rad(15.0))
    edge_margin: float = 0.002
    contact_tol: float = 0.003
    filter_tau: float = 0.01

    @property
    def hold_force(self) -> float:
        """Pull-off force limit F in [N]."""
        return float(np.pi * self.cup_radius**2 * self.vacuum * self.efficiency)

    @property
    def shear_force(self) -> float:
        return self.friction * self.hold_force

    @property
    def peel_moment(self) -> float:
        """[N m]"""
        return self.hold_force * self.cup_radius / 2


@dataclass(frozen=True)
class SealCheck:
    """Why a seal did or did not form. tilt: [rad]; edge: lip clearance to the nearest face edge [m]
    (negative: the lip overhangs); gap: lip-to-face distance [m]."""

    ok: bool
    reason: str
    tilt: float = float("nan")
    edge: float = float("nan")
    gap: float = float("nan")


@dataclass(frozen=True)
class Load:
    """Weld wrench on the held box at the cup centre: pull [N] (>0 away from the cup), shear [N],
    peel [N m], and the combined ratio to the vacuum's limits (raw and filtered)."""

    pull: float
    shear: float
    peel: float
    ratio: float
    filtered: float


class Suction:
    """The vacuum of one cup acting on a set of box slots (one weld equality per slot)."""

    def __init__(self, model: mujoco.MjModel, cup_body: int, cup_geom: int, tcp_site: int,
                 box_bodies, box_geoms, welds, spec: VacuumSpec = VacuumSpec()):
        self.m = model
        self.spec = spec
        self.cup_body, self.cup_geom, self.tcp = int(cup_body), int(cup_geom), int(tcp_site)
        self.box_bodies = np.asarray(box_bodies, int)
        self.box_geoms = np.asarray(box_geoms, int)
        self.welds = np.asarray(welds, int)
        self.held: int | None = None
        self._filtered = 0.0
        self._vec = np.zeros(0)
        self._ne_set = 0  # how many leading entries of _vec hold equality forces
        self._views_of = None  # the MjData whose array views _views holds
        self._views = ()
        self._res = np.zeros(model.nv)
        self._alpha = min(1.0, model.opt.timestep / spec.filter_tau)
        # the box geom's body may hang under the body that carries the free joint (composer frames)
        jb = []
        for b in self.box_bodies:
            while model.body_dofnum[b] == 0 and b > 0:
                b = model.body_parentid[b]
            jb.append(int(b))
        self._joint_body = np.array(jb)
        self._dof = model.body_dofadr[self._joint_body]

    def touching(self, d: mujoco.MjData) -> int | None:
        """Slot whose box the cup touches, or None."""
        g = d.contact.geom[: d.ncon]
        other = np.concatenate([g[g[:, 0] == self.cup_geom, 1], g[g[:, 1] == self.cup_geom, 0]])
        hit = np.nonzero(np.isin(self.box_geoms, other))[0]
        return int(hit[0]) if hit.size else None

    def check_seal(self, d: mujoco.MjData, slot: int) -> SealCheck:
        """Apply the seal rule to the cup on box `slot` (see module docstring)."""
        s = self.spec
        g = self.box_geoms[slot]
        R = d.geom_xmat[g].reshape(3, 3)
        half = self.m.geom_size[g]
        axis = d.site_xmat[self.tcp].reshape(3, 3)[:, 2]  # cup axis, pointing at the part
        dots = R.T @ axis
        k = int(np.argmax(np.abs(dots)))
        sign = -np.sign(dots[k])  # face normal points back at the cup
        tilt = float(np.arccos(np.clip(abs(dots[k]), -1.0, 1.0)))
        p = R.T @ (d.site_xpos[self.tcp] - d.geom_xpos[g])
        gap = float(sign * p[k] - half[k])
        others = [i for i in range(3) if i != k]
        edge = float(min(half[i] - abs(p[i]) for i in others) - s.cup_radius)
        if tilt > s.max_tilt:
            return SealCheck(False, f"face tilted {np.rad2deg(tilt):.1f} deg > {np.rad2deg(s.max_tilt):.1f}", tilt, edge, gap)
        if edge < s.edge_margin:
            return SealCheck(False, f"lip {edge * 1e3:.1f} mm from the face edge < {s.edge_margin * 1e3:.1f} mm", tilt, edge, gap)
        if abs(gap) > s.contact_tol:
            return SealCheck(False, f"lip {gap * 1e3:.1f} mm off the face", tilt, edge, gap)
        return SealCheck(True, "sealed", tilt, edge, gap)

    def try_grip(self, d: mujoco.MjData) -> tuple[int | None, SealCheck]:
        """Seal on the touched box if the rule allows; returns (slot or None, check)."""
        slot = self.touching(d)
        if slot is None:
            return None, SealCheck(False, "cup touches no box")
        chk = self.check_seal(d, slot)
        if chk.ok:
            self.attach(d, slot)
        return (slot if chk.ok else None), chk

    def attach(self, d: mujoco.MjData, slot: int) -> None:
        """Turn on the weld cup<-box at the current relative pose."""
        eq = self.welds[slot]
        cb, bb = self.cup_body, self.box_bodies[slot]
        Rc = d.xmat[cb].reshape(3, 3)
        relpos = Rc.T @ (d.xpos[bb] - d.xpos[cb])
        qc_inv = np.zeros(4)
        mujoco.mju_negQuat(qc_inv, d.xquat[cb])
        relq = np.zeros(4)
        mujoco.mju_mulQuat(relq, qc_inv, d.xquat[bb])
        # anchor 0: with relpose given, MuJoCo puts body1's anchor at relpos + anchor, body2's at anchor
        # (a non-zero anchor here would snap the box); the wrench is taken at the cup centre in load()
        self.m.eq_data[eq, 0:3] = 0.0
        self.m.eq_data[eq, 3:6] = relpos
        self.m.eq_data[eq, 6:10] = relq
        self.m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1
        # the sealed cup is covered by the box: its lip contact would fight the weld
        self._cup_bits = (int(self.m.geom_contype[self.cup_geom]), int(self.m.geom_conaffinity[self.cup_geom]))
        self.m.geom_contype[self.cup_geom] = 0
        self.m.geom_conaffinity[self.cup_geom] = 0
        self.held = int(slot)
        self._filtered = 0.0

    def release(self, d: mujoco.MjData) -> None:
        if self.held is not None:
            d.eq_active[self.welds[self.held]] = 0
            self.m.geom_contype[self.cup_geom], self.m.geom_conaffinity[self.cup_geom] = self._cup_bits
        self.held = None
        self._filtered = 0.0

    def load(self, d: mujoco.MjData) -> Load | None:
        """Wrench the weld puts on the held box (after mj_step: efc_force of this step)."""
        if self.held is None:
            return None
        # equality rows come first in MuJoCo's constraint list, and only the held box's weld is active
        ne, nefc = d.ne, d.nefc
        if ne == 0:
            return Load(0.0, 0.0, 0.0, 0.0, self._filtered)
        if self._vec.shape[0] != nefc:
            self._vec = np.zeros(nefc)
        elif self._ne_set > ne:
            self._vec[ne:self._ne_set] = 0.0
        self._vec[:ne] = d.efc_force[:ne]
        self._ne_set = ne
        mujoco.mj_mulJacTVec(self.m, d, self._res, self._vec)
        if d is not self._views_of:  # fixed-size MjData arrays: views taken once per MjData
            self._views_of = d
            self._views = d.xmat, d.xpos, d.site_xmat, d.site_xpos
        xmat, xpos, site_xmat, site_xpos = self._views
        jb = self._joint_body[self.held]               # body carrying the box's free joint
        dof = self._dof[self.held]
        # 3-vector algebra on Python floats: a dozen tiny numpy calls would cost more than the physics step
        fx, fy, fz, tx, ty, tz = self._res[dof:dof + 6].tolist()   # world-frame force at that body's origin
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = xmat[jb].tolist()
        # free-joint torques are in the body frame
        ox, oy, oz = r00 * tx + r01 * ty + r02 * tz, r10 * tx + r11 * ty + r12 * tz, r20 * tx + r21 * ty + r22 * tz
        px, py, pz = site_xpos[self.tcp].tolist()
        bx, by, bz = xpos[jb].tolist()
        rx, ry, rz = px - bx, py - by, pz - bz
        # moment about the cup centre
        cx, cy, cz = ox - (ry * fz - rz * fy), oy - (rz * fx - rx * fz), oz - (rx * fy - ry * fx)
        S = site_xmat[self.tcp].tolist()
        ax, ay, az = S[2], S[5], S[8]                  # cup axis (third column)
        pull = -(fx * ax + fy * ay + fz * az)          # force pulling the box towards the cup
        shear = math.sqrt((fx + pull * ax) ** 2 + (fy + pull * ay) ** 2 + (fz + pull * az) ** 2)
        tc = cx * ax + cy * ay + cz * az
        peel = math.sqrt((cx - tc * ax) ** 2 + (cy - tc * ay) ** 2 + (cz - tc * az) ** 2)
        s = self.spec
        normal = s.hold_force + max(-pull, 0.0)  # a box pressed onto its support loads the lip harder
        ratio = max(pull, 0.0) / s.hold_force + shear / (s.friction * normal) + peel / (normal * s.cup_radius / 2)
        self._filtered += self._alpha * (ratio - self._filtered)
        return Load(pull, shear, peel, ratio, self._filtered)

    def update(self, d: mujoco.MjData) -> bool:
        """Monitor the hold after a step; release and return True when the vacuum lets go."""
        ld = self.load(d)
        if ld is not None and ld.filtered > 1.0:
            self.release(d)
            return True
        return False
