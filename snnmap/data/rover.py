"""Differential-drive rover: the paper's four commands, motor lag, wheel imperfections.

A command ``(r, l)`` in {+1, -1}^2 sets the right and left wheel speed targets to
``r * w0`` and ``l * w0`` with w0 = 2 pi rad/s (Sec. II-B); the on-board PID (Sec. II-A)
is modelled as a first-order lag with time constant ``motor_tau``. Body motion of a
differential drive with wheel radii rR, rL and effective track b:

    v     = (rR wR + rL wL) / 2            forward speed, m/s
    omega = (rR wR - rL wL) / b            yaw rate, rad/s (counter-clockwise positive)

integrated with the midpoint rule at ``physics_hz`` (100 Hz, ten steps per 10 fps frame):
theta_mid = theta + omega dt / 2, x += v cos(theta_mid) dt, y += v sin(theta_mid) dt.

Figures (ours: the paper gives only the 2 pi rad/s wheel speed): wheel radius 3.3 cm and
track 16 cm (a small hobby rover), so straight speed v0 = 0.207 m/s and in-place turn rate
2 v0 / b = 2.59 rad/s (148 deg/s, ~15 deg per frame). Commands: (1, 1) forward,
(-1, -1) reverse, (1, -1) turn left (counter-clockwise), (-1, 1) turn right.

``track`` is the *effective* track b of the kinematics above, the one scalar that sets the
in-place turn rate without changing the straight speed: a skid-steered rover scrubs its
tyres when it turns in place and turns slower than its wheel spacing says, as if its track
were wider. The paper gives no turn rate; ``snnmap data generate --rover track=B`` changes
it (the EKF's odometry and the operator's extrapolation read the same b, so they stay
consistent with the rover and only its turn rate changes), and the README's calibration of
the environment chooses one.

Imperfections drawn per sequence (:class:`RoverVariation`): each true wheel radius is off
its nominal by N(0, 1 %), the effective track is 2-10 % wider than nominal (tyre skid in
in-place turns), and every physics step adds white body-velocity noise (floor bumps). The
wheel encoders see the true wheel speeds; odometry that assumes nominal radius and track
therefore drifts, which is what the EKF corrects.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from snnmap.data.bounds import Bound, Rule, bounded, bounds, check_fields, check_rules, parse_changes

FORWARD = (1, 1)
REVERSE = (-1, -1)
LEFT = (1, -1)
RIGHT = (-1, 1)
COMMANDS: tuple[tuple[int, int], ...] = (FORWARD, LEFT, RIGHT, REVERSE)


@dataclass(frozen=True)
class RoverSpec:
    """Nominal rover geometry and drive; see the module docstring for the sources.

    Units: wheel_radius, track (effective, sets the turn rate) and body_radius m,
    wheel_speed rad/s, motor_tau s, physics_hz Hz. Each field's range is its ``bound``
    metadata, and :data:`ROVER_RULES` bound the straight speed and the turn rate they give
    (the operator cannot steer a rover outside those); construction refuses anything else
    with a one-line SnnmapError.
    """

    wheel_radius: float = field(default=0.033, metadata=bounded(Bound(0.01, 0.2, "m")))
    track: float = field(default=0.16, metadata=bounded(Bound(0.04, 2.0, "m")))
    wheel_speed: float = field(default=2.0 * math.pi, metadata=bounded(Bound(0.5, 100.0, "rad/s")))
    body_radius: float = field(default=0.12, metadata=bounded(Bound(0.02, 0.25, "m")))
    motor_tau: float = field(default=0.06, metadata=bounded(Bound(0.001, 0.2, "s")))
    physics_hz: float = field(default=100.0, metadata=bounded(Bound(10.0, 10000.0, "Hz")))

    def __post_init__(self) -> None:
        check_fields(self, "--rover")
        check_rules(self, ROVER_RULES, lambda name: ("--rover", getattr(self, name)))

    def parse(self, items: list[str]) -> RoverSpec:
        """A copy with ``FIELD=VALUE`` changes (the command line's ``--rover``; SI units)."""
        return dataclasses.replace(self, **parse_changes("--rover", items, bounds(RoverSpec)))

    @property
    def speed(self) -> float:
        """Nominal straight-line speed, m/s."""
        return self.wheel_radius * self.wheel_speed

    @property
    def turn_rate(self) -> float:
        """Nominal in-place turn rate, rad/s."""
        return 2.0 * self.speed / self.track

    def body_velocity(self, wheels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal (v, omega) from wheel speeds ``[..., 2]`` (right, left) in rad/s."""
        w = np.asarray(wheels, dtype=float)
        r = self.wheel_radius
        return r * (w[..., 0] + w[..., 1]) / 2.0, r * (w[..., 0] - w[..., 1]) / self.track


ROVER_RULES: tuple[Rule, ...] = (
    Rule("the straight speed wheel_radius x wheel_speed", ("wheel_radius", "wheel_speed"), lambda s: s.speed,
         Bound(0.1, 1.0, "m/s"), "slower, no drive reaches the goal in time; faster, the operator cannot stop short of the walls"),
    Rule("the in-place turn rate 2 x wheel_radius x wheel_speed / track", ("wheel_radius", "wheel_speed", "track"), lambda s: s.turn_rate,
         Bound(0.4, 6.0, "rad/s"), "slower, the turns take the whole drive; faster, the operator cannot stop a turn on target"),
)


@dataclass(frozen=True)
class RoverVariation:
    """One physical rover's deviations from :class:`RoverSpec` (drawn per sequence)."""

    radius_right: float = 1.0
    radius_left: float = 1.0
    track_scale: float = 1.0
    speed_noise: float = 0.0
    yaw_noise: float = 0.0

    @staticmethod
    def draw(rng: np.random.Generator) -> RoverVariation:
        """Radii N(1, 0.01), track x U(1.02, 1.10), 5 mm/s and 0.03 rad/s step noise."""
        rr, rl = rng.normal(1.0, 0.01, size=2)
        return RoverVariation(float(rr), float(rl), float(rng.uniform(1.02, 1.10)), 0.005, 0.03)


@dataclass(frozen=True)
class RoverState:
    """True pose (m, m, rad) and wheel speeds (rad/s, right and left)."""

    x: float
    y: float
    theta: float
    wheel_right: float = 0.0
    wheel_left: float = 0.0


@dataclass(frozen=True)
class FrameMotion:
    """What happened during one frame, one row per physics step (end of the step)."""

    times: np.ndarray  # float64 [S], seconds after the frame start
    poses: np.ndarray  # float64 [S, 3] true (x, y, theta)
    wheels: np.ndarray  # float64 [S, 2] true wheel speeds (right, left), rad/s


def drive(
    spec: RoverSpec,
    variation: RoverVariation,
    state: RoverState,
    command: tuple[int, int],
    duration: float,
    rng: np.random.Generator,
) -> tuple[RoverState, FrameMotion]:
    """Apply ``command`` for ``duration`` seconds; return the new state and the motion."""
    steps = max(1, round(duration * spec.physics_hz))
    dt = duration / steps
    lag = 1.0 - math.exp(-dt / spec.motor_tau)
    target_r, target_l = command[0] * spec.wheel_speed, command[1] * spec.wheel_speed
    r = spec.wheel_radius
    rr, rl, b = r * variation.radius_right, r * variation.radius_left, spec.track * variation.track_scale
    noise = rng.standard_normal((steps, 2))
    x, y, th, wr, wl = state.x, state.y, state.theta, state.wheel_right, state.wheel_left
    poses = np.empty((steps, 3))
    wheels = np.empty((steps, 2))
    for i in range(steps):
        wr += (target_r - wr) * lag
        wl += (target_l - wl) * lag
        v = (rr * wr + rl * wl) / 2.0 + variation.speed_noise * noise[i, 0]
        om = (rr * wr - rl * wl) / b + variation.yaw_noise * noise[i, 1]
        mid = th + om * dt / 2.0
        x += v * math.cos(mid) * dt
        y += v * math.sin(mid) * dt
        th += om * dt
        poses[i] = (x, y, th)
        wheels[i] = (wr, wl)
    times = dt * np.arange(1, steps + 1)
    return RoverState(x, y, th, wr, wl), FrameMotion(times, poses, wheels)
