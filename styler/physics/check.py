"""The physics check: can this arm, with these servos, perform a trajectory as it will be streamed?

Five checks on a smooth representation of the trajectory (its interpolating C² spline, sampled
at `check_rate`): joint limits with a margin, joint speed, required torque against the servo's
voltage-limited band and RMS torque against its continuous rating, collisions, and a forward
simulation of the servos following the goal stream (tracking error, saturation).

How the servo's back-EMF enters. A Dynamixel at fixed supply voltage gives at most
τs·(1 − ω/ω0) at the output while turning at ω in the direction of the torque, and at least
−τs·(1 + ω/ω0). The MJCF models this with an actuator clamped at ±τs plus joint damping
b = τs/ω0: the torque reaching the joint is actuator force − b·ω, which spans exactly that band.
So the damping is not a load to be overcome: the check computes the *mechanical* torque the
joint needs (inertia including armature, gravity, Coriolis, Coulomb friction — mj_inverse with
the damper disabled) and compares it with the band `Servo.torque_band(ω, derate)`. At
derate 1 this is the same as asking that the actuator force, mechanical torque + b·ω, stay
within ±τs.

Frictionloss: in mj_inverse it is a soft constraint whose inverse force depends on the solver's
impedance rather than on the motion, so it is disabled there and added as Coulomb friction
f·tanh(ω/0.01 rad/s): the motor pays it whenever the joint moves and gets no help from it at
rest. Heat uses the same mechanical torque, since motor current (heat) follows it: a first-order
estimate that carries over from one motion to the next (styler.physics.heat). A one-shot check
assumes what came before and after (`CheckLimits.heat_before`, `heat_after`): by default the
servos held the first pose long enough to settle, and hold the last pose on afterwards.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields

import mujoco
import numpy as np
from scipy.interpolate import make_smoothing_spline

from styler.errors import InputError
from styler.motion.numbers import is_real
from styler.motion.trajectory import Trajectory, check_rate
from styler.physics import heat
from styler.physics.sim import simulate
from styler.physics.variants import scratch, variant
from styler.robot.arm import JOINTS, Arm, load_arm

KINDS: tuple[str, ...] = (
    "limit", "velocity", "torque", "heat", "collision", "tracking", "hand_speed",
)
"""Violation kinds; `hand_speed` only appears when `CheckLimits.hand_speed_limit` is set."""

UNITS: dict[str, str] = {
    "limit": "rad", "velocity": "rad/s", "torque": "N·m", "heat": "N·m",
    "collision": "m", "tracking": "rad", "hand_speed": "m/s",
}
"""SI unit of a violation's value and limit, by kind."""

FRICTION_SPEED = 0.01
"""rad/s: Coulomb friction is f·tanh(ω/FRICTION_SPEED), so a joint at rest pays none."""

LAG_STEP = 0.005
"""s: resolution of the per-joint servo lag search."""

HAND_SITE = "hand"


@dataclass(frozen=True)
class CheckLimits:
    """Thresholds and rates of the check (SI units: rad, rad/s, N·m, m, s, Hz).

    `tracking_tolerance` applies to the *shape* error: the simulated joint against the
    trajectory delayed by that joint's best constant lag (0 to `max_lag`). Position servos at
    default P gains lag their goal by about b/kp = 40-70 ms (damping over gain, the velocity
    error constant) and sag under gravity; a constant lag does not change what the motion shows,
    while lost amplitude, overshoot and saturation do. The raw error (the simulated joint against
    its goal at the same instant) is what the hardware's supervisor watches, stopping the arm
    beyond `safety.tracking_error_limit` (0.35 rad in hw/arm9.toml): `tracking_limit`
    keeps it 0.05 rad inside that, for the real servos' differences from the model (None: off).
    `smoothing_cutoff` (Hz) replaces the interpolating spline with a smoothing spline whose
    gain is 1/(1 + (f/cutoff)⁴), for noisy or quantised input such as recorded positions: off by
    default because the hardware streams the samples as they are, jitter included.
    """

    margin: float = 0.02  # rad, kept clear of each joint limit
    velocity_fraction: float = 0.9  # of each servo's no-load speed
    velocity_limit: float | None = None  # rad/s, for every joint, on top of the fraction
    derate: float = 0.8  # of the voltage-limited torque band, for peaks
    collision_tolerance: float = 0.002  # m of penetration allowed (coarse collision shapes)
    tracking_tolerance: float = 0.15  # rad, shape error after removing the servo lag
    tracking_limit: float | None = 0.30  # rad, raw error: see above
    max_lag: float = 0.12  # s, the longest lag not counted as shape error
    hand_speed_limit: float | None = None  # m/s, hand site speed (people nearby)
    check_rate: float = 200.0  # Hz, samples of the spline for limits, speed, torque, contacts
    control_rate: float = 100.0  # Hz, goal stream rate of the simulation
    simulate: bool = True  # run the forward simulation (tracking, saturation)
    smoothing_cutoff: float | None = None  # Hz, see above
    heat_before: str = heat.HOLD  # "hold": the first pose was held to steady state; "cold"
    heat_after: str = heat.HOLD  # "hold": the last pose is held on; "none": nothing assumed

    def __post_init__(self) -> None:
        positive = ("check_rate", "control_rate", "velocity_fraction", "derate",
                    "tracking_tolerance")
        non_negative = ("margin", "collision_tolerance", "max_lag")
        optional = ("velocity_limit", "hand_speed_limit", "smoothing_cutoff", "tracking_limit")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("heat_before", "heat_after"):
                allowed = (heat.HOLD, heat.COLD) if f.name == "heat_before" else (heat.HOLD,
                                                                                  "none")
                if value not in allowed:
                    raise InputError(f"must be {' or '.join(allowed)}, got {value!r}",
                                     field=f.name)
                continue
            if f.name == "simulate":
                if not isinstance(value, bool):
                    raise InputError(f"must be true or false, got {value!r}", field=f.name)
                continue
            if value is None and f.name in optional:
                continue
            if not is_real(value):
                raise InputError(f"must be a number, got {value!r}", field=f.name)
            if not math.isfinite(value):
                raise InputError(f"must be finite, got {value:g}", field=f.name)
            if f.name in non_negative and value < 0:
                raise InputError(f"must be non-negative, got {value:g}", field=f.name)
            if (f.name in positive or f.name in optional) and value <= 0:
                raise InputError(f"must be positive, got {value:g}", field=f.name)
            if f.name in ("check_rate", "control_rate"):
                check_rate(value, f.name)
        if self.derate > 1:
            raise InputError(f"must be in (0, 1], got {self.derate:g}", field="derate")


DEFAULT_LIMITS = CheckLimits()
"""The default thresholds (one shared immutable value)."""


@dataclass(frozen=True)
class JointReport:
    """One joint's figures over the motion (SI units).

    `peak_torque` is the largest |required mechanical torque| over the motion, at
    `peak_torque_time`. `worst_torque` and `worst_torque_limit` are magnitudes at the instant of
    least headroom `worst_torque_time`: the torque and the derated band edge on its side at that
    speed. Tracking figures are None when the simulation was skipped.
    """

    name: str
    servo: str
    range_min: float  # rad
    range_max: float  # rad
    min_limit_margin: float  # rad to the nearest joint limit (negative: outside the range)
    peak_velocity: float  # rad/s, |ω| max
    velocity_limit: float  # rad/s
    peak_torque: float  # N·m, |τ| max
    peak_torque_time: float  # s
    worst_torque: float  # N·m, |τ| at the least headroom
    worst_torque_limit: float  # N·m, the band edge there
    worst_torque_time: float  # s
    rms_torque: float  # N·m, over this motion alone
    rms_limit: float  # N·m (continuous rating)
    heat: float  # peak heat over the motion, (τ/τc)² low-passed (styler.physics.heat): ≤ 1 ok
    heat_end: float  # heat at the end
    hold_torque: float  # N·m, |τ| to hold the last pose still
    tracking_rmse: float | None  # rad, simulated against the trajectory at the same instant
    tracking_max: float | None  # rad
    tracking_lag: float | None  # s, the constant lag that fits best
    tracking_shape: float | None  # rad, max error after removing that lag
    saturation: float | None  # fraction of time the actuator is at its force clamp


@dataclass(frozen=True)
class Violation:
    """One episode of one check failing: a run of consecutive samples.

    `joint` is the joint name, or `geom1/geom2` for a collision, or `hand` for hand speed.
    `time` is the first sample, `duration` the time the run covers, `count` its samples;
    `value` and `limit` (magnitudes, SI, see `UNITS`) are taken at the worst sample
    `worst_time`. For `limit`, `value` is the joint position and `limit` the bound with margin.
    `source` is "simulated" for tracking and for collisions of the simulated (lagging) arm.
    """

    kind: str
    joint: str
    time: float
    value: float
    limit: float
    duration: float
    count: int
    worst_time: float
    source: str = "path"  # "path": the trajectory itself; "simulated": the simulated servos


@dataclass(frozen=True)
class Report:
    """The verdict: feasible when there is no violation; per-joint figures and the episodes."""

    feasible: bool
    joints: tuple[JointReport, ...]
    violations: tuple[Violation, ...]
    duration: float  # s
    rate: float  # Hz, check samples
    control_rate: float | None  # Hz, simulated goal stream (None: not simulated)
    peak_hand_speed: float  # m/s
    limits: CheckLimits

    def to_dict(self) -> dict:
        """Plain JSON-ready values (SI units)."""
        return asdict(self)

    @property
    def kinds(self) -> set[str]:
        """The violation kinds present."""
        return {v.kind for v in self.violations}

    def joint(self, name: str) -> JointReport:
        """The report of one joint by name."""
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no joint {name!r}; joints: {', '.join(JOINTS)}")


@dataclass(frozen=True, eq=False)
class TorqueProfile:
    """Per-sample required mechanical torque and the derated band at each sample's speed."""

    times: np.ndarray  # (n,) s
    position: np.ndarray  # (n, 9) rad
    velocity: np.ndarray  # (n, 9) rad/s
    acceleration: np.ndarray  # (n, 9) rad/s²
    torque: np.ndarray  # (n, 9) N·m
    band_lo: np.ndarray  # (n, 9) N·m
    band_hi: np.ndarray  # (n, 9) N·m

    def __iter__(self):
        """Unpacks as (times, torque, band_lo, band_hi), the torque panel of `styler.show.plot`."""
        return iter((self.times, self.torque, self.band_lo, self.band_hi))


def required_torques(
    trajectory: Trajectory, arm: Arm | None = None, *, limits: CheckLimits = DEFAULT_LIMITS
) -> TorqueProfile:
    """Mechanical torque each joint needs along the trajectory, and the band it must stay in.

    torque = M(q)·q̈ + c(q, q̇) + g(q) + f·tanh(q̇/0.01) (M includes armature; f the model's
    frictionloss as Coulomb friction), from mj_inverse on a copy of the model with limits,
    contacts, frictionloss and the damper disabled; the damper is the back-EMF, which the band
    −d·τs(1 + ω/ω0) ≤ τ ≤ d·τs(1 − ω/ω0) already accounts for (d = `limits.derate`).
    """
    arm = arm or load_arm()
    times, q, qd, qdd = _motion(trajectory, limits)
    return _profile(arm, times, q, qd, qdd, limits.derate)


def check(
    trajectory: Trajectory, arm: Arm | None = None, *, limits: CheckLimits = DEFAULT_LIMITS,
    heat_start: np.ndarray | None = None,
) -> Report:
    """Check a trajectory against the arm's joint limits, servos and collision shapes.

    On the spline sampled at `limits.check_rate`: joint limits less the margin, speed against
    the no-load speed fraction, required mechanical torque against the derated voltage-limited
    band at that speed (see the module docstring), the servos' heat against their continuous
    rating (styler.physics.heat: from `heat_start`, per joint, or what `limits.heat_before`
    assumes came before; and, with `limits.heat_after` "hold", holding the last pose on),
    penetrations beyond the tolerance; then, unless
    `limits.simulate` is off, the simulated servos' tracking (see `CheckLimits`) and the
    collisions of the path they actually take. Never raises on an infeasible motion: every
    failing check becomes a `Violation`.
    """
    arm = arm or load_arm()
    times, q, qd, qdd = _motion(trajectory, limits)
    period = float(times[1] - times[0])
    profile = _profile(arm, times, q, qd, qdd, limits.derate)
    contacts, hand = _contacts_and_hand(arm, q, limits.collision_tolerance)
    hand_speed = np.linalg.norm(np.gradient(hand, times, axis=0), axis=1)
    violations: list[Violation] = []

    lo, hi = arm.lower + limits.margin, arm.upper - limits.margin
    below, above = lo - q, q - hi
    excess = np.maximum(below, above)
    bound = np.where(below > above, lo, hi)
    margin = np.minimum(q - arm.lower, arm.upper - q)

    no_load = np.array([s.no_load_speed for s in arm.servos])
    vlimit = limits.velocity_fraction * no_load
    if limits.velocity_limit is not None:
        vlimit = np.minimum(vlimit, limits.velocity_limit)
    speed = np.abs(qd)

    tau = profile.torque
    edge = np.where(tau >= 0, profile.band_hi, -profile.band_lo)
    tau_excess = np.abs(tau) - edge
    worst = np.argmax(tau_excess, axis=0)
    peak = np.argmax(np.abs(tau), axis=0)
    rms = np.sqrt(np.mean(tau**2, axis=0))
    continuous = np.array([s.continuous_torque for s in arm.servos])
    hold = _holding_torque(arm, q[-1])
    start = (heat_start if heat_start is not None else
             heat.initial(limits.heat_before, _holding_torque(arm, q[0]), continuous))
    warm = heat.heat(times, tau, continuous, start)

    for j, name in enumerate(JOINTS):
        violations += _episodes("limit", name, times, period, excess[:, j] > 0, excess[:, j],
                                q[:, j], bound[:, j])
        violations += _episodes("velocity", name, times, period, speed[:, j] > vlimit[j],
                                speed[:, j], speed[:, j], np.full(len(times), vlimit[j]))
        violations += _episodes("torque", name, times, period, tau_excess[:, j] > 0,
                                tau_excess[:, j], np.abs(tau[:, j]), np.maximum(edge[:, j], 0))
        violations += _episodes("heat", name, times, period, warm[:, j] > 1.0, warm[:, j],
                                continuous[j] * np.sqrt(warm[:, j]),
                                np.full(len(times), continuous[j]))
        if limits.heat_after == heat.HOLD and abs(hold[j]) > continuous[j]:
            violations.append(Violation("heat", name, float(times[-1]), float(abs(hold[j])),
                                        float(continuous[j]), 0.0, 1, float(times[-1])))
    for pair, (mask, depth) in contacts.items():
        violations += _episodes("collision", pair, times, period, mask, depth, depth,
                                np.full(len(times), limits.collision_tolerance))
    if limits.hand_speed_limit is not None:
        violations += _episodes("hand_speed", HAND_SITE, times, period,
                                hand_speed > limits.hand_speed_limit, hand_speed, hand_speed,
                                np.full(len(times), limits.hand_speed_limit))

    tracking = _tracking(trajectory, arm, limits) if limits.simulate else None
    if tracking is not None:
        violations += tracking.violations

    joints = tuple(
        JointReport(
            name=name,
            servo=arm.servos[j].name,
            range_min=float(q[:, j].min()),
            range_max=float(q[:, j].max()),
            min_limit_margin=float(margin[:, j].min()),
            peak_velocity=float(speed[:, j].max()),
            velocity_limit=float(vlimit[j]),
            peak_torque=float(abs(tau[peak[j], j])),
            peak_torque_time=float(times[peak[j]]),
            worst_torque=float(abs(tau[worst[j], j])),
            worst_torque_limit=float(max(edge[worst[j], j], 0.0)),
            worst_torque_time=float(times[worst[j]]),
            rms_torque=float(rms[j]),
            rms_limit=float(continuous[j]),
            heat=float(warm[:, j].max()),
            heat_end=float(warm[-1, j]),
            hold_torque=float(abs(hold[j])),
            tracking_rmse=None if tracking is None else float(tracking.rmse[j]),
            tracking_max=None if tracking is None else float(tracking.max[j]),
            tracking_lag=None if tracking is None else float(tracking.lag[j]),
            tracking_shape=None if tracking is None else float(tracking.shape[j]),
            saturation=None if tracking is None else float(tracking.saturation[j]),
        )
        for j, name in enumerate(JOINTS)
    )
    violations.sort(key=lambda v: (v.time, KINDS.index(v.kind), v.joint))
    return Report(
        feasible=not violations,
        joints=joints,
        violations=tuple(violations),
        duration=trajectory.duration,
        rate=float(1.0 / period),
        control_rate=limits.control_rate if limits.simulate else None,
        peak_hand_speed=float(hand_speed.max()),
        limits=limits,
    )


def format_report(report: Report) -> str:
    """A readable table of the per-joint figures, then the violations grouped by kind and joint."""
    simulated = report.control_rate is not None
    head = (f"{'joint':<14}{'servo':<12}{'range used':>15}{'margin':>8}{'speed/limit':>13}"
            f"{'peak torque':>12}{'at':>6}{'worst torque/limit':>19}{'at':>6}{'heat':>7}")
    if simulated:
        head += f"{'track rmse/max':>16}{'lag':>6}{'shape':>7}{'sat':>6}"
    units = (f"{'':<26}{'rad':>15}{'rad':>8}{'rad/s':>13}{'N·m':>12}{'s':>6}{'N·m':>19}{'s':>6}"
             f"{'%':>7}")
    if simulated:
        units += f"{'rad':>16}{'s':>6}{'rad':>7}{'':>6}"
    lines = [
        f"{'feasible' if report.feasible else 'NOT feasible'}: {report.duration:.2f} s checked "
        f"at {report.rate:g} Hz" + (f", simulated at {report.control_rate:g} Hz goals"
                                    if simulated else ", not simulated")
        + f"; peak hand speed {report.peak_hand_speed:.2f} m/s",
        head,
        units,
    ]
    for j in report.joints:
        row = (f"{j.name:<14}{j.servo:<12}{j.range_min:>7.2f}..{j.range_max:<6.2f}"
               f"{j.min_limit_margin:>8.2f}{j.peak_velocity:>7.2f}/{j.velocity_limit:<5.2f}"
               f"{j.peak_torque:>12.2f}{j.peak_torque_time:>6.2f}"
               f"{j.worst_torque:>12.2f}/{j.worst_torque_limit:<6.2f}{j.worst_torque_time:>6.2f}"
               f"{100 * j.heat:>7.0f}")
        if simulated:
            row += (f"{j.tracking_rmse:>9.3f}/{j.tracking_max:<6.3f}{j.tracking_lag:>6.3f}"
                    f"{j.tracking_shape:>7.3f}{j.saturation:>6.0%}")
        lines.append(row)
    if report.violations:
        lines.append("violations:")
    groups: dict[tuple[str, str, str], list[Violation]] = {}
    for v in report.violations:
        groups.setdefault((v.kind, v.joint, v.source), []).append(v)
    for (kind, joint, source), episodes in groups.items():
        worst = max(episodes, key=lambda v: abs(v.value - v.limit) if kind == "limit"
                    else v.value - v.limit)
        total = sum(v.duration for v in episodes)
        scale, unit = (1000.0, "mm") if kind == "collision" else (1.0, UNITS[kind])
        where = f"{joint} (simulated)" if kind == "collision" and source == "simulated" else joint
        count = f"{len(episodes)} episodes, " if len(episodes) > 1 else ""
        lines.append(
            f"  {kind:<10} {where:<22} from {episodes[0].time:6.2f} s, {count}{total:.2f} s; "
            f"worst {worst.value * scale:.3f} {_relation(kind, worst)} "
            f"{worst.limit * scale:.3f} {unit} at {worst.worst_time:.2f} s"
        )
    return "\n".join(lines)


def _relation(kind: str, v: Violation) -> str:
    if kind == "limit":
        return "<" if v.value < v.limit else ">"
    return ">"


# --- internals -------------------------------------------------------------------------------


def required_torque(trajectory: Trajectory, arm: Arm | None = None,
                    limits: CheckLimits = DEFAULT_LIMITS) -> tuple[np.ndarray, np.ndarray]:
    """Check sample times (n,) and the mechanical torque (n, 9) each joint needs there, as the
    check computes it (smooth derivatives, damper off: see the module docstring)."""
    arm = arm or load_arm()
    times, q, qd, qdd = _motion(trajectory, limits)
    return times, _profile(arm, times, q, qd, qdd, limits.derate).torque


def _motion(trajectory: Trajectory, limits: CheckLimits):
    """Sample times and q, q̇, q̈ (n, 9) from the trajectory's smooth representation."""
    t0, t1 = float(trajectory.times[0]), float(trajectory.times[-1])
    n = max(2, math.ceil(trajectory.duration * limits.check_rate - 1e-9) + 1)
    times = np.linspace(t0, t1, n)
    spline = _spline(trajectory, limits.smoothing_cutoff)
    return times, spline(times), spline(times, 1), spline(times, 2)


def _spline(trajectory: Trajectory, cutoff: float | None) -> Callable:
    """Interpolating C² spline, or a smoothing one with gain 1/(1 + (f/cutoff)⁴).

    The discrete smoothing spline Σ(y − s)² + λ∫s''² over samples h apart filters like a
    continuous one with weight 1/h, so λ = 1/(h·(2π·cutoff)⁴) puts its half-gain at `cutoff`.
    """
    if cutoff is None or len(trajectory) < 5:
        return trajectory.spline()
    h = float(np.mean(np.diff(trajectory.times)))
    lam = 1.0 / (h * (2.0 * np.pi * cutoff) ** 4)
    return make_smoothing_spline(trajectory.times, trajectory.positions, lam=lam)


def _profile(arm: Arm, times, q, qd, qdd, derate: float) -> TorqueProfile:
    off = mujoco.mjtDisableBit
    model = variant(arm.model, int(off.mjDSBL_LIMIT) | int(off.mjDSBL_CONTACT)
                    | int(off.mjDSBL_FRICTIONLOSS) | int(off.mjDSBL_DAMPER))
    data = scratch(model)
    qadr, dadr = arm.qpos_index, arm.dof_index
    qpos = np.tile(model.qpos0, (len(times), 1))
    qpos[:, qadr] = q
    qvel = np.zeros((len(times), model.nv))
    qvel[:, dadr] = qd
    qacc = np.zeros_like(qvel)
    qacc[:, dadr] = qdd
    tau = np.empty((len(times), model.nv))
    for k in range(len(times)):
        data.qpos[:] = qpos[k]
        data.qvel[:] = qvel[k]
        data.qacc[:] = qacc[k]
        mujoco.mj_inverse(model, data)
        tau[k] = data.qfrc_inverse
    torque = tau[:, dadr] + arm.model.dof_frictionloss[dadr] * np.tanh(qd / FRICTION_SPEED)
    lo = np.empty_like(torque)
    hi = np.empty_like(torque)
    for j, servo in enumerate(arm.servos):
        lo[:, j], hi[:, j] = servo.torque_band(qd[:, j], derate)
    return TorqueProfile(times, q, qd, qdd, torque, lo, hi)


def _holding_torque(arm: Arm, pose: np.ndarray) -> np.ndarray:
    """Torque (9,) each joint needs to hold `pose` still: gravity less the springs."""
    return _profile(arm, np.zeros(1), pose[None], np.zeros((1, len(pose))),
                    np.zeros((1, len(pose))), 1.0).torque[0]


def _contacts_and_hand(arm: Arm, q: np.ndarray, tolerance: float):
    """Penetrations deeper than `tolerance` by geom pair ({"a/b": (mask, depth)}) and the hand
    site's path (n, 3), from MuJoCo's collision detection at each sample."""
    model = arm.model
    data = scratch(model)
    qpos = np.tile(model.qpos0, (len(q), 1))
    qpos[:, arm.qpos_index] = q
    site = model.site(HAND_SITE).id
    hand = np.empty((len(q), 3))
    hits: list[tuple[int, int, int, float]] = []
    for k in range(len(q)):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        hand[k] = data.site_xpos[site]
        if data.ncon:
            dist = data.contact.dist[: data.ncon]
            geom = data.contact.geom[: data.ncon]
            for i in np.flatnonzero(dist < -tolerance):
                a, b = sorted((int(geom[i, 0]), int(geom[i, 1])))
                hits.append((k, a, b, -float(dist[i])))
    pairs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for k, a, b, depth in hits:
        key = f"{_geom_name(model, a)}/{_geom_name(model, b)}"
        mask, deepest = pairs.setdefault(key, (np.zeros(len(q), bool), np.zeros(len(q))))
        mask[k] = True
        deepest[k] = max(deepest[k], depth)
    return pairs, hand


def _geom_name(model: mujoco.MjModel, geom: int) -> str:
    name = model.geom(geom).name
    return name or model.body(int(model.geom_bodyid[geom])).name


def _episodes(kind: str, joint: str, times: np.ndarray, period: float, mask: np.ndarray,
              badness: np.ndarray, value: np.ndarray, limit: np.ndarray,
              source: str = "path") -> list[Violation]:
    """Runs of consecutive True samples in `mask` as Violations, valued at their worst sample."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    out = []
    for run in runs:
        w = run[np.argmax(badness[run])]
        out.append(Violation(kind, joint, float(times[run[0]]), float(value[w]), float(limit[w]),
                             float(times[run[-1]] - times[run[0]] + period), len(run),
                             float(times[w]), source))
    return out


@dataclass(frozen=True, eq=False)
class _Tracking:
    rmse: np.ndarray
    max: np.ndarray
    lag: np.ndarray
    shape: np.ndarray
    saturation: np.ndarray
    violations: list[Violation]


def _tracking(trajectory: Trajectory, arm: Arm, limits: CheckLimits) -> _Tracking:
    """Simulate the goal stream and measure how the servos follow it (see `CheckLimits`).

    The simulation ignores contacts, so tracking measures the servos alone; the simulated path
    is then checked for collisions like the trajectory's own (a lagging arm takes another path).
    """
    sim = simulate(trajectory, arm, control_rate=limits.control_rate, contacts=False)
    spline = trajectory.spline()
    t0 = float(trajectory.times[0])
    err = sim.qpos - spline(sim.times)
    # The lag search and the path's collisions use the control ticks, the errors every step.
    stride = max(1, round(1.0 / (sim.timestep * limits.control_rate)))
    coarse_t, coarse_q = sim.times[::stride], sim.qpos[::stride]
    lags = np.arange(0.0, limits.max_lag + 1e-9, LAG_STEP)
    shifted = spline(np.maximum(coarse_t[None, :] - lags[:, None], t0).ravel())
    lagged = coarse_q[None] - shifted.reshape(len(lags), len(coarse_t), -1)
    best = np.argmin(np.mean(lagged**2, axis=1), axis=0)
    shape_err = np.empty_like(err)
    for b in np.unique(best):
        cols = best == b
        ref = spline(np.maximum(sim.times - lags[b], t0))
        shape_err[:, cols] = np.abs(sim.qpos[:, cols] - ref[:, cols])
    violations: list[Violation] = []
    over = shape_err > limits.tracking_tolerance
    raw = np.abs(err)
    far = raw > (np.inf if limits.tracking_limit is None else limits.tracking_limit)
    for j, name in enumerate(JOINTS):
        violations += _episodes("tracking", name, sim.times, sim.timestep, over[:, j],
                                shape_err[:, j], shape_err[:, j],
                                np.full(len(sim.times), limits.tracking_tolerance), "simulated")
        if far[:, j].any():
            violations += _episodes("tracking", name, sim.times, sim.timestep, far[:, j],
                                    raw[:, j], raw[:, j],
                                    np.full(len(sim.times), limits.tracking_limit), "simulated")
    contacts, _ = _contacts_and_hand(arm, coarse_q, limits.collision_tolerance)
    for pair, (mask, depth) in contacts.items():
        violations += _episodes("collision", pair, coarse_t, stride * sim.timestep, mask, depth,
                                depth, np.full(len(coarse_t), limits.collision_tolerance),
                                "simulated")
    return _Tracking(
        rmse=np.sqrt(np.mean(err**2, axis=0)),
        max=np.abs(err).max(axis=0),
        lag=lags[best],
        shape=shape_err.max(axis=0),
        saturation=sim.saturated.mean(axis=0),
        violations=violations,
    )

