"""Simulated recordings: operator + rover + RPLIDAR + EKF -> spike-image sequences.

One drive, at 10 fps (frame k at t_k = k / fps): the operator looks at the (delayed)
rover and presses a key C_k, the rover drives with it for one frame at 100 Hz, the LIDAR
samples continuously along the true trajectory, the EKF fuses encoder odometry with the
modelled scan-matching pose, and frame k stores (spike image of the scan up to t_k, EKF
state at t_k, C_k), plus what the operator decided C_k from: the pose it perceived and
its distributions over the four keys given its full and its public state
(:class:`~snnmap.data.operator.Decision`; the predictability ceiling,
:mod:`snnmap.training.ceiling`). The operators are drawn from
``GeneratorSettings.operator`` (:class:`~snnmap.data.operator.OperatorSettings`, stored
in the manifest; ``snnmap data generate --operator FIELD=VALUE``). A generated drive ends
on the frame the operator sees the rover at the goal (that frame is not stored). The paper gives both "about 1 minute" and "around
200 frames" at 10 fps per sequence; the rooms here are sized for the latter (20-25 s).

Determinism: sequence i of a dataset with seed s draws everything from
``numpy.random.SeedSequence([s, i])`` (split into independent streams for the drive, the
LIDAR and the state sensors), so a sequence does not depend on how many others there are,
and the same seed gives byte-identical files. Configurations go round-robin
(:func:`~snnmap.data.arena.configuration_for`): 38 sequences give 7, 7, 6, 6, 6, 6
(the paper's 38 cannot split evenly over six configurations).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from snnmap.data.arena import CONFIGURATIONS, Arena, configuration_for, get_arena
from snnmap.data.bounds import Bound, Rule, check_rules
from snnmap.data.dataset import Dataset, Sequence, load_dataset, write_dataset
from snnmap.data.ekf import EkfNoise, odometry, run_ekf, scan_match
from snnmap.data.lidar import LidarSpec, Scans, scan_frames
from snnmap.data.operator import Decision, NoPathError, Operator, OperatorSettings, one_hot
from snnmap.data.rover import LEFT, RIGHT, RoverSpec, RoverState, RoverVariation, drive
from snnmap.data.spikes import SpikeGrid, spike_frames
from snnmap.errors import SnnmapError


@dataclass(frozen=True)
class GeneratorSettings:
    """Everything a generated dataset depends on besides the seed (stored in the manifest)."""

    fps: float = 10.0
    max_frames: int = 600
    start_jitter_xy: float = 0.05
    start_jitter_theta: float = math.radians(5.0)
    rover: RoverSpec = field(default_factory=RoverSpec)
    lidar: LidarSpec = field(default_factory=LidarSpec)
    grid: SpikeGrid = field(default_factory=SpikeGrid)
    ekf: EkfNoise = field(default_factory=EkfNoise)
    operator: OperatorSettings = field(default_factory=OperatorSettings)

    def __post_init__(self) -> None:
        check_rules(self, GENERATOR_RULES, self._flagged)

    def _flagged(self, name: str) -> tuple[str, object]:
        """(flag, value) of a rule field: ``rover.FIELD`` or ``operator.FIELD``."""
        group, _, field_name = name.partition(".")
        if group == "rover":
            return "--rover", getattr(self.rover, field_name)
        return "--operator", self.operator.values()[field_name]

    def to_dict(self) -> dict:
        """JSON-ready nested dict."""
        return dataclasses.asdict(self)


CLEARANCE = 0.4
"""The widest planning clearance (m) that every drive can keep: the gap between the two walls
of straight-staggered leaves a plan at most 0.46 m, and a rover with more than 0.4 m to keep
no longer reliably gets through it."""

GENERATOR_RULES: tuple[Rule, ...] = (
    Rule("the planning clearance body_radius + margin", ("rover.body_radius", "operator.margin"),
         lambda g: g.rover.body_radius + g.operator.habits.margin, Bound(0.0, CLEARANCE, "m"),
         "more does not fit between the walls of straight-staggered; lower --rover body_radius or --operator margin"),
)


class GenerationError(SnnmapError, RuntimeError):
    """Valid settings that still make no usable drive; the message says which setting to change.

    A RuntimeError too, as the generator raised before, so callers that skip unfinished
    drives keep working.
    """


@dataclass(frozen=True, eq=False)
class Drive:
    """One simulated drive of T frames (arrays float64 unless noted)."""

    arena: Arena
    times: np.ndarray  # [T] frame times, s
    truth: np.ndarray  # [T, 5] true (x, y, vx, vy, theta), theta wrapped
    states: np.ndarray  # [T, 5] EKF estimate
    commands: np.ndarray  # int8 [T, 2]
    scans: Scans  # [T, N]
    spikes: np.ndarray  # uint8 [T, S, S]
    trajectory_times: np.ndarray  # [P] physics-step times, s
    trajectory: np.ndarray  # [P, 3] true poses, theta unwrapped
    encoder: np.ndarray  # [T, steps, 2] measured wheel speeds during the frame before k
    reached_goal: bool
    perceived: np.ndarray  # [T, 3] the pose the operator decided from (x, y, theta)
    odds_full: np.ndarray  # [T, 4] P(command) over COMMANDS given the operator's full state
    odds_public: np.ndarray  # [T, 4] the same given its public state (snnmap.data.operator)
    pausing: np.ndarray  # bool [T] frames of a pause (the operator's, not stored)


def _streams(seed: int, index: int) -> tuple[np.random.Generator, ...]:
    return tuple(np.random.default_rng(s) for s in np.random.SeedSequence([seed, index]).spawn(3))


def simulate_drive(
    arena: Arena,
    settings: GeneratorSettings,
    streams: tuple[np.random.Generator, np.random.Generator, np.random.Generator],
    max_frames: int | None = None,
    stop_at_goal: bool = True,
) -> Drive:
    """Drive ``arena`` once. ``streams`` = (drive, lidar, sensors) generators.

    With ``stop_at_goal=False`` the drive lasts exactly ``max_frames`` frames and the
    operator pauses (alternating turns) once at the goal. Raises :class:`GenerationError`
    when the operator finds no path, the rover starts at the goal or the state estimate
    fails numerically; a drive that runs out of frames comes back with ``reached_goal`` False.
    """
    rng, rng_lidar, rng_sensor = streams
    spec, frame_dt = settings.rover, 1.0 / settings.fps
    limit = settings.max_frames if max_frames is None else max_frames
    if not (isinstance(limit, int) and limit > 0):
        raise SnnmapError(f"max_frames must be a positive integer, not {limit!r}")
    variation = RoverVariation.draw(rng)
    operator = Operator(arena, spec, settings.operator.draw(rng), rng)
    x0, y0 = np.asarray(arena.start) + rng.normal(0.0, settings.start_jitter_xy, 2)
    state = RoverState(float(x0), float(y0), arena.start_heading + float(rng.normal(0.0, settings.start_jitter_theta)))
    poses = [np.array([state.x, state.y, state.theta])]
    states = [state]
    commands: list[tuple[int, int]] = []
    decisions: list[Decision] = []
    pausing: list[bool] = []
    motions = []
    reached = False
    try:
        while len(commands) < limit:
            decision = operator.decide(poses, commands)
            if decision is None:
                reached = True
                if stop_at_goal:
                    break
                command = LEFT if len(commands) % 2 == 0 else RIGHT  # the scripted wobble at the goal: certain
                decision = Decision(command, operator.perceive(poses, commands), one_hot(command), one_hot(command))
            decisions.append(decision)
            pausing.append(operator.pause is not None)
            command = decision.command
            commands.append(command)
            state, motion = drive(spec, variation, state, command, frame_dt, rng)
            motions.append(motion)
            poses.append(np.array([state.x, state.y, state.theta]))
            states.append(state)
    except NoPathError:
        raise GenerationError(
            f"no path to the goal in arena {arena.name} from ({state.x:.2f}, {state.y:.2f}) m: the rover (--rover body_radius "
            f"{spec.body_radius:g} m, plus --operator margin {operator.profile.margin:g} m) does not fit between the walls there; "
            "lower --rover body_radius or --operator margin"
        ) from None
    if not commands:
        away = float(np.linalg.norm(np.array([state.x, state.y]) - np.asarray(arena.goal)))
        raise GenerationError(
            f"the drive in arena {arena.name} has no frames: the rover starts {away:.2f} m from the goal, within --operator "
            f"goal_radius {operator.profile.goal_radius:g} m; lower goal_radius or start further from the goal"
        )
    frames = len(commands)
    times = np.arange(frames) * frame_dt
    pose = np.array(poses[:frames])
    r = spec.wheel_radius
    speed = np.array(
        [(r * variation.radius_right * s.wheel_right + r * variation.radius_left * s.wheel_left) / 2.0 for s in states[:frames]]
    )
    wrapped = np.pi - np.mod(np.pi - pose[:, 2], 2.0 * np.pi)
    truth = np.stack([pose[:, 0], pose[:, 1], speed * np.cos(pose[:, 2]), speed * np.sin(pose[:, 2]), wrapped], axis=1)
    traj_t = np.concatenate([[0.0]] + [k * frame_dt + m.times for k, m in enumerate(motions)])
    traj = np.concatenate([poses[0][None]] + [m.poses for m in motions])
    steps = motions[0].wheels.shape[0]
    encoder = np.zeros((frames, steps, 2))
    if frames > 1:
        encoder[1:] = np.stack([m.wheels for m in motions[: frames - 1]])
        encoder[1:] += rng_sensor.normal(0.0, settings.ekf.encoder_sigma, encoder[1:].shape)
    odo = odometry(spec, encoder, frame_dt / steps)
    measured = scan_match(pose, settings.ekf, rng_sensor)
    nominal = np.array([arena.start[0], arena.start[1], arena.start_heading])
    try:
        estimate = run_ekf(odo, measured, nominal, settings.ekf)
    except np.linalg.LinAlgError as exc:
        raise GenerationError(_broke_down(arena, settings, str(exc))) from None
    if not np.isfinite(estimate).all():
        raise GenerationError(_broke_down(arena, settings, "not finite"))
    scans = scan_frames(settings.lidar, arena.segments(), traj_t, traj, times, rng_lidar)
    return Drive(
        arena=arena,
        times=times,
        truth=truth,
        states=estimate,
        commands=np.array(commands, dtype=np.int8),
        scans=scans,
        spikes=spike_frames(scans.angles, scans.distances, settings.grid),
        trajectory_times=traj_t,
        trajectory=traj,
        encoder=encoder,
        reached_goal=reached,
        perceived=np.array([d.perceived for d in decisions]),
        odds_full=np.array([d.full for d in decisions]),
        odds_public=np.array([d.public for d in decisions]),
        pausing=np.array(pausing),
    )


def _broke_down(arena: Arena, settings: GeneratorSettings, why: str) -> str:
    spec = settings.rover
    return (
        f"the state estimate (EKF) of the drive in arena {arena.name} broke down numerically ({why}): keep the rover's straight "
        f"speed ({spec.speed:.3g} m/s) and turn rate ({spec.turn_rate:.3g} rad/s) in range with --rover wheel_speed, "
        "wheel_radius and track, and every noise of GeneratorSettings.ekf positive"
    )


def _unfinished(settings: GeneratorSettings, run: Drive) -> str:
    """Why ``run`` did not reach the goal, from what its frames did, and which settings to change."""
    keys = run.commands.astype(int)
    forward = (keys == 1).all(axis=1) & ~run.pausing
    reversing = (keys == -1).all(axis=1) & ~run.pausing
    shares = {"forward": forward.mean(), "pausing": run.pausing.mean(), "turning": 1.0 - forward.mean() - reversing.mean() - run.pausing.mean(),
              "reversing": reversing.mean()}
    habits, spec = settings.operator.habits, settings.rover
    if shares["pausing"] >= 0.3:
        advice = f"it paused too often: lower --operator pause_prob ({habits.pause_prob:g}), pause_frames or initial_pause"
    elif shares["reversing"] >= 0.15:
        advice = (f"it kept reversing or backing off walls: lower --operator reverse_prob ({habits.reverse_prob:g}) or start_tolerance "
                  f"({habits.start_tolerance:.3g} rad), or raise --operator margin ({habits.margin:g} m)")
    elif shares["turning"] >= 0.3:
        advice = ("it kept turning to and fro: lower --operator overshoot_prob or reaction_frames or --rover motor_tau (they stop turns late), "
                  "raise --operator anticipation, start_tolerance or stop_tolerance, or turn slower with a wider --rover track "
                  f"(it turns at {spec.turn_rate:.3g} rad/s)")
    else:
        advice = f"it drove too slowly: raise --rover wheel_speed or wheel_radius (its straight speed is {spec.speed:.3g} m/s)"
    away = float(np.linalg.norm(run.truth[-1, :2] - np.asarray(run.arena.goal)))
    spent = ", ".join(f"{share:.0%} {kind}" for kind, share in shares.items())
    return (f"the drive in arena {run.arena.name} did not reach the goal in {len(run.commands)} frames: it ended {away:.2f} m "
            f"from it, its frames {spent}; {advice}")


def simulate_sequence(index: int, seed: int = 0, settings: GeneratorSettings | None = None) -> Sequence:
    """Sequence ``index`` of the dataset with ``seed`` (configuration round-robin).

    Raises :class:`GenerationError` when the drive cannot be made or does not reach the goal
    within ``settings.max_frames``.
    """
    settings = settings or GeneratorSettings()
    arena = get_arena(configuration_for(index))
    try:
        run = simulate_drive(arena, settings, _streams(seed, index))
    except GenerationError as exc:
        raise GenerationError(f"sequence {index} (seed {seed}): {exc}") from None
    if not run.reached_goal:
        raise GenerationError(f"sequence {index} (seed {seed}): {_unfinished(settings, run)}")
    frames, samples = run.scans.angles.shape
    return Sequence(
        name=f"seq_{index:03d}",
        configuration=arena.name,
        spikes=run.spikes,
        states=run.states.astype(np.float32),
        commands=run.commands,
        times=run.times,
        scan_angles=run.scans.angles,
        scan_distances=run.scans.distances,
        scan_quality=run.scans.quality,
        scan_lengths=np.full(frames, samples, dtype=np.int32),
        truth=run.truth.astype(np.float32),
        operator_pose=run.perceived.astype(np.float32),
        operator_p_full=run.odds_full.astype(np.float32),
        operator_p_public=run.odds_public.astype(np.float32),
    )


def generate_dataset(
    out_dir: str | os.PathLike,
    sequences: int = 38,
    seed: int = 0,
    progress: bool = True,
    settings: GeneratorSettings | None = None,
    overwrite: bool = False,
) -> Dataset:
    """Simulate ``sequences`` drives and write them as a dataset folder; returns it loaded.

    The folder is built under a temporary name beside ``out_dir`` and renamed at the end.
    """
    if not isinstance(sequences, int) or sequences < 1:
        raise SnnmapError(f"sequences must be a positive integer, got {sequences!r}; pass e.g. sequences=38")
    from tqdm.auto import tqdm

    from snnmap import __version__

    settings = settings or GeneratorSettings()

    def produce() -> Iterator[Sequence]:
        for index in tqdm(range(sequences), desc="generating sequences", unit="seq", disable=not progress):
            yield simulate_sequence(index, seed, settings)

    generator = {"seed": seed, "sequences": sequences, "snnmap_version": __version__, "settings": settings.to_dict()}
    grid = {"size": settings.grid.size, "extent": settings.grid.extent}
    path = write_dataset(produce(), out_dir, source="generated", fps=settings.fps, grid=grid, generator=generator, overwrite=overwrite)
    return load_dataset(path)


def sample_inputs(frames: int, batch: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Network inputs from ``batch`` short simulated drives of ``frames`` frames, in memory.

    Returns lidar float32 ``[T, B, 1, 59, 59]`` (0/1 spikes) and kinematics float32
    ``[T, B, 5]`` (EKF x, y, vx, vy, theta). Drive b uses a random configuration.
    """
    if not (isinstance(frames, int) and frames > 0 and isinstance(batch, int) and batch > 0):
        raise SnnmapError(f"sample_inputs needs positive integer frames and batch, got frames={frames!r} batch={batch!r}")
    settings = GeneratorSettings()
    lidar = np.empty((frames, batch, 1, settings.grid.size, settings.grid.size), dtype=np.float32)
    kinematics = np.empty((frames, batch, 5), dtype=np.float32)
    for b in range(batch):
        streams = _streams(seed, 1_000_000 + b)
        arena = get_arena(CONFIGURATIONS[int(streams[0].integers(len(CONFIGURATIONS)))])
        run = simulate_drive(arena, settings, streams, max_frames=frames, stop_at_goal=False)
        lidar[:, b, 0] = run.spikes
        kinematics[:, b] = run.states
    return lidar, kinematics
