"""Cell profiles: how imperfect the twin's cell is, as data (assets/cell/profiles.json, a source for every value).

A profile has six groups, each one imperfection of a real cell:
  cartons     : each box's outer size and mass drawn around its catalogue entry (tolerance, bulge, contents);
  friction    : each box's cardboard friction drawn from a range;
  calibration : per episode, where the camera really is against the calibration file (`T_bin_cam`), and where
                the arm thinks the bin is against where it is (`T_base_bin`);
  pick        : how well the cell knows the held box's pose (twin.task.GraspSensing), per pick;
  servo       : set-point latency, and a per-episode joint offset the encoders do not see;
  cup         : a compliant bellows cup (spring-damper hinges across the cup axis, a slide along it) instead of
                a rigid one.
`ideal` is the twin as built; `real` draws every group. `profile.only("cartons", ...)` keeps those groups and
takes the rest from `ideal`: one imperfection alone, as the ablation needs. The random generator is passed in;
a group whose values are zero draws nothing, so `ideal` leaves every other random stream as it was.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from agents.jsonfile import JsonFileError, read_json

PROFILES_JSON = Path(__file__).resolve().parent.parent / "assets" / "cell" / "profiles.json"
SCHEMA = "boxtwin.cell_profile/1"
PRESETS = ("ideal", "real")
GROUPS = ("cartons", "friction", "calibration", "pick", "servo", "cup")


class ProfileError(ValueError):
    """A profile that cannot be used; the message names the key and its valid range."""


@dataclass(frozen=True)
class Cartons:
    """size_tol_mm: +- [mm] per outer side, uniform; bulge_mm: 0..b [mm] extra height, uniform; mass_rel: +- fraction
    of the catalogue mass, uniform. Drawn per box."""

    size_tol_mm: float = 0.0
    bulge_mm: float = 0.0
    mass_rel: float = 0.0


@dataclass(frozen=True)
class Friction:
    """range: (lo, hi) cardboard-on-cardboard friction, drawn per box, uniform; lo == hi: one value; None: the box
    set's own value (agents.boxes BoxSet.friction) for every box."""

    range: tuple[float, float] | None = None


@dataclass(frozen=True)
class CalibrationResidual:
    """Per-episode Gaussian errors, per axis: T_bin_cam (the camera's true pose against the calibration file) in
    [mm] and [deg]; T_base_bin (where the arm aims against where the bin is) in [mm] per axis and [deg] about z."""

    T_bin_cam_sigma_mm: float = 0.0
    T_bin_cam_sigma_deg: float = 0.0
    T_base_bin_sigma_mm: float = 0.0
    T_base_bin_sigma_deg: float = 0.0


@dataclass(frozen=True)
class PickSensing:
    """Gaussian error of the sensed held-box pose, drawn per pick: xy [mm] per axis, yaw [deg]."""

    xy_sigma_mm: float = 0.5
    yaw_sigma_deg: float = 0.2


@dataclass(frozen=True)
class Servo:
    """delay_ms: [ms] set-point latency (rounded to physics steps); joint_offset_sigma_deg: [deg] per joint, drawn
    per episode: the servos hold the set-point plus this offset and the encoders report the set-point."""

    delay_ms: float = 0.0
    joint_offset_sigma_deg: float = 0.0


@dataclass(frozen=True)
class Cup:
    """The bellows: compliant or a rigid weld. tilt_stiffness [N m/rad] and tilt_range [deg] of two hinges across
    the cup axis; axial_stiffness [N/m] and +- axial_stroke [mm] of a slide along it; damping_ratio of both,
    against a 0.35 kg carton hanging 50 mm under the cup."""

    compliant: bool = False
    tilt_stiffness_Nm_per_rad: float = 0.0
    tilt_range_deg: float = 0.0
    axial_stiffness_N_per_m: float = 0.0
    axial_stroke_mm: float = 0.0
    damping_ratio: float = 0.0

    REF_MASS_KG = 0.35  # carton the damping is tuned against (mid-catalogue env2r mass)
    REF_ARM_M = 0.05    # [m] its centre under the hinge

    @property
    def tilt_damping(self) -> float:
        """[N m s/rad] from the damping ratio and the reference carton's inertia about the hinge."""
        inertia = self.REF_MASS_KG * self.REF_ARM_M ** 2
        return float(2 * self.damping_ratio * np.sqrt(self.tilt_stiffness_Nm_per_rad * inertia))

    @property
    def axial_damping(self) -> float:
        """[N s/m] from the damping ratio and the reference carton's mass."""
        return float(2 * self.damping_ratio * np.sqrt(self.axial_stiffness_N_per_m * self.REF_MASS_KG))


@dataclass(frozen=True)
class CellProfile:
    """One profile: its name and the six groups (see the module docstring)."""

    name: str = "ideal"
    cartons: Cartons = Cartons()
    friction: Friction = Friction()
    calibration: CalibrationResidual = CalibrationResidual()
    pick: PickSensing = PickSensing()
    servo: Servo = Servo()
    cup: Cup = Cup()

    def only(self, *groups: str) -> "CellProfile":
        """This profile's `groups`, `ideal`'s others; named e.g. 'real:cartons'."""
        if not groups:
            raise ProfileError(f"name at least one profile group after ':'; groups: {', '.join(GROUPS)}")
        bad = [g for g in groups if g not in GROUPS]
        if bad:
            raise ProfileError(f"unknown profile group {bad[0]!r}; groups: {', '.join(GROUPS)}")
        base = load_profile("ideal")
        return replace(base, name=f"{self.name}:{'+'.join(groups)}", **{g: getattr(self, g) for g in groups})

    # draws (the random generator passed in) --------------------------------------------------------
    def draw_box(self, size_mm, mass_g: float, rng: np.random.Generator) -> tuple[tuple[float, float, float], float, float | None]:
        """(outer size [mm], mass [g], friction or None for the box set's) of one carton of catalogue size `size_mm`
        and mass `mass_g`."""
        c, fr = self.cartons, self.friction.range
        size = tuple(float(s) for s in size_mm)
        if c.size_tol_mm > 0:
            size = tuple(float(s + rng.uniform(-c.size_tol_mm, c.size_tol_mm)) for s in size)
        if c.bulge_mm > 0:
            size = (size[0], size[1], float(size[2] + rng.uniform(0.0, c.bulge_mm)))
        mass = float(mass_g)
        if c.mass_rel > 0:
            mass = float(mass_g * (1.0 + rng.uniform(-c.mass_rel, c.mass_rel)))
        friction = None if fr is None else float(fr[0] if fr[1] <= fr[0] else rng.uniform(*fr))
        return size, mass, friction

    def draw_camera_error(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        """(translation [m] (3,), rotation vector [rad] (3,)) of the camera's true pose in its calibrated frame, or
        None when the calibration is exact."""
        k = self.calibration
        if k.T_bin_cam_sigma_mm <= 0 and k.T_bin_cam_sigma_deg <= 0:
            return None
        return rng.normal(0.0, k.T_bin_cam_sigma_mm * 1e-3, 3), rng.normal(0.0, np.deg2rad(k.T_bin_cam_sigma_deg), 3)

    def draw_bin_error(self, rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
        """(offset [m] (3,), yaw [rad]) of where the arm aims the bin frame against where the bin is, or None."""
        k = self.calibration
        if k.T_base_bin_sigma_mm <= 0 and k.T_base_bin_sigma_deg <= 0:
            return None
        return rng.normal(0.0, k.T_base_bin_sigma_mm * 1e-3, 3), float(rng.normal(0.0, np.deg2rad(k.T_base_bin_sigma_deg)))

    def draw_joint_offset(self, rng: np.random.Generator, n: int = 6) -> np.ndarray | None:
        """[rad] (n,) per-joint offset for one episode, or None."""
        s = self.servo.joint_offset_sigma_deg
        return None if s <= 0 else rng.normal(0.0, np.deg2rad(s), n)

    def is_ideal(self) -> bool:
        """Whether every group equals the ideal preset's (the name aside); load_profile caches the preset."""
        ideal = load_profile("ideal")
        return all(getattr(self, g) == getattr(ideal, g) for g in GROUPS)


# loading -----------------------------------------------------------------------------------------------
# key -> (low, high) valid range, inclusive
RANGES = {
    ("cartons", "size_tol_mm"): (0.0, 10.0), ("cartons", "bulge_mm"): (0.0, 10.0), ("cartons", "mass_rel"): (0.0, 0.9),
    ("friction", "range"): (0.01, 2.0),
    ("calibration", "T_bin_cam_sigma_mm"): (0.0, 20.0), ("calibration", "T_bin_cam_sigma_deg"): (0.0, 5.0),
    ("calibration", "T_base_bin_sigma_mm"): (0.0, 20.0), ("calibration", "T_base_bin_sigma_deg"): (0.0, 5.0),
    ("pick", "xy_sigma_mm"): (0.0, 20.0), ("pick", "yaw_sigma_deg"): (0.0, 10.0),
    ("servo", "delay_ms"): (0.0, 100.0), ("servo", "joint_offset_sigma_deg"): (0.0, 2.0),
    ("cup", "tilt_stiffness_Nm_per_rad"): (0.0, 1000.0), ("cup", "tilt_range_deg"): (0.0, 45.0),
    ("cup", "axial_stiffness_N_per_m"): (0.0, 1e6), ("cup", "axial_stroke_mm"): (0.0, 30.0),
    ("cup", "damping_ratio"): (0.0, 2.0),
}
CLASSES = {"cartons": Cartons, "friction": Friction, "calibration": CalibrationResidual, "pick": PickSensing,
           "servo": Servo, "cup": Cup}


def _value(where: str, group: str, key: str, entry):
    v = entry.get("value") if isinstance(entry, dict) else entry
    if isinstance(entry, dict) and not str(entry.get("source", "")).strip():
        raise ProfileError(f"{where}: {group}.{key} has no source; every value says where it came from")
    if key == "compliant":
        if not isinstance(v, bool):
            raise ProfileError(f"{where}: {group}.{key} must be true or false, got {v!r}")
        return v
    lo, hi = RANGES[(group, key)]
    if key == "range" and v is None:
        return None
    vals = v if key == "range" else [v]
    if key == "range" and not (isinstance(v, list) and len(v) == 2):
        raise ProfileError(f"{where}: {group}.{key} must be [low, high] in {lo}..{hi}, got {v!r}")
    for x in vals:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x) or not lo <= x <= hi:
            raise ProfileError(f"{where}: {group}.{key} must be a number in {lo}..{hi}, got {x!r}")
    if key == "range":
        if v[0] > v[1]:
            raise ProfileError(f"{where}: {group}.{key} must be [low, high] with low <= high, got {v!r}")
        return (float(v[0]), float(v[1]))
    return float(v)


def profile_from_dict(d: dict, name: str, where: str) -> CellProfile:
    """Build a CellProfile from one preset's JSON object; ProfileError naming the key on a bad value."""
    if not isinstance(d, dict):
        raise ProfileError(f"{where}: a profile is an object with the groups {', '.join(GROUPS)}")
    extra = sorted(set(d) - set(GROUPS))
    if extra:
        raise ProfileError(f"{where}: unknown group {extra[0]!r}; groups: {', '.join(GROUPS)}")
    groups = {}
    for g in GROUPS:
        if g not in d:
            raise ProfileError(f"{where}: missing group {g!r} (groups: {', '.join(GROUPS)})")
        cls = CLASSES[g]
        keys = [f.name for f in fields(cls)]
        body = d[g]
        if not isinstance(body, dict):
            raise ProfileError(f"{where}: {g} must be an object with {', '.join(keys)}")
        unknown = sorted(set(body) - set(keys))
        if unknown:
            raise ProfileError(f"{where}: unknown key {g}.{unknown[0]}; keys: {', '.join(keys)}")
        missing = [k for k in keys if k not in body]
        if missing:
            raise ProfileError(f"{where}: missing key {g}.{missing[0]} (valid range: {RANGES.get((g, missing[0]), 'true/false')})")
        groups[g] = cls(**{k: _value(where, g, k, body[k]) for k in keys})
    cup = groups["cup"]
    if cup.compliant and (cup.tilt_stiffness_Nm_per_rad <= 0 or cup.axial_stiffness_N_per_m <= 0 or cup.tilt_range_deg <= 0
                          or cup.axial_stroke_mm <= 0):
        raise ProfileError(f"{where}: a compliant cup needs cup.tilt_stiffness_Nm_per_rad, cup.axial_stiffness_N_per_m, "
                           f"cup.tilt_range_deg and cup.axial_stroke_mm > 0")
    return CellProfile(name=name, **groups)


_CACHE: dict[str, CellProfile] = {}


def load_profile(spec: str | CellProfile | None = "ideal") -> CellProfile:
    """A preset name (ideal, real), a JSON file ({"schema": SCHEMA, "presets": {name: profile}} or one profile
    object {"cartons": ..., ...}, each value {"value": v, "source": "..."}), or either followed by `:group+group`
    for those groups alone (`real:cup`, `real:cartons+friction`). ProfileError on anything else."""
    if isinstance(spec, CellProfile):
        return spec
    spec = "ideal" if spec is None else str(spec)
    if spec in _CACHE:
        return _CACHE[spec]
    if ":" in spec and not Path(spec).exists():  # NAME:group+group, e.g. real:cup (one imperfection alone)
        base, groups = spec.rsplit(":", 1)
        prof = load_profile(base).only(*[g for g in groups.split("+") if g])
        _CACHE[spec] = prof
        return prof
    if spec in PRESETS:
        doc = read_json(PROFILES_JSON)
        prof = profile_from_dict(doc["presets"][spec], spec, f"profile {spec!r}")
    else:
        p = Path(spec)
        if not p.suffix == ".json" and not p.exists():
            raise ProfileError(f"unknown profile {spec!r}; use one of {', '.join(PRESETS)} or a profile JSON file")
        try:
            doc = read_json(p)
        except JsonFileError as e:
            raise ProfileError(f"profile file {spec}: {e}; use one of {', '.join(PRESETS)} or a valid JSON file") from None
        if isinstance(doc, dict) and "presets" in doc:
            if doc.get("schema") != SCHEMA:
                raise ProfileError(f"profile file {spec}: schema must be {SCHEMA!r}, got {doc.get('schema')!r}")
            if not isinstance(doc["presets"], dict) or len(doc["presets"]) != 1:
                raise ProfileError(f"profile file {spec}: a file passed as --profile holds one profile (presets has "
                                   f"{len(doc['presets']) if isinstance(doc['presets'], dict) else 'no'} entries)")
            (name, body), = doc["presets"].items()
        else:
            name, body = p.stem, doc
        prof = profile_from_dict(body, name, f"profile file {spec}")
    _CACHE[spec] = prof
    return prof
