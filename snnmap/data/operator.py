"""The human operator: plans the shortest way round the walls and drives it with four keys.

Planning (:func:`plan_path`): a visibility graph. Every wall segment is inflated by the
clearance c = body radius + margin into a rectangle; its four corners (pushed out by 5 %)
plus the start and the goal are the nodes, an edge joins two nodes when the straight move
between them stays at least c from every wall and inside the room shrunk by c, and
Dijkstra (scipy.sparse.csgraph) gives the shortest path. Room-boundary clearance is kept by
dropping corners closer than c to it (the shrunk room is convex, so its edges stay inside).

Driving (:class:`Operator`, one decision per 10 fps frame, all randomness from the seeded
generator):

* perception: the operator sees the rover as it was ``reaction_frames`` frames ago and
  extrapolates the motion of the keys pressed since then, scaled by ``anticipation``
  (< 1: under-compensation, so turns overshoot);
* heading: turn in place (opposite wheels) towards the furthest waypoint still in clear
  view when the bearing error exceeds ``start_tolerance``; stop when it falls under a
  per-turn ``stop_tolerance`` or changes sign, and with ``overshoot_prob`` hold the key one
  frame too long; otherwise drive straight (both wheels +1);
* pauses: there is no stop command, so a pause is an even number of frames alternating
  turn-left / turn-right (net rotation about zero, the rover wobbles in place); every
  sequence starts with such a pause and they recur with ``pause_prob`` per straight frame;
* reverse is rare: a mistaken 1-frame reverse with ``reverse_prob`` per straight frame,
  and a 2-frame backing-off (then re-planning) when the nose comes within 4 cm of the
  body-radius of a wall;
* the drive ends when the perceived rover is within ``goal_radius`` of the goal.

Settings (:class:`OperatorProfile`, one operator; :class:`OperatorSettings`, the operators
of a dataset, stored in its manifest). "Predictability" is how well the key can be known
before it is pressed (see below):

===================== ================= ============ ===================================================
field                 unit              default      meaning; effect on predictability
===================== ================= ============ ===================================================
reaction_frames       frames (0.1 s)    drawn 1 / 2  perception delay; a longer one makes turns start and
                                        (p 0.6/0.4)  stop later than the current view says, so the key
                                                     lags what the network sees (drawn per sequence:
                                                     ``OperatorSettings.reaction_frames``/``_weights``)
anticipation          1                 U(0.6, 1.0)  fraction of the delayed motion extrapolated; < 1
                                                     overshoots turns (drawn per sequence)
start_tolerance       rad               20 deg       bearing error that triggers a turn (turn trigger);
                                                     smaller: more, shorter turns (more key changes)
stop_tolerance        rad (low, high)   3-10 deg     a turn ends under a tolerance drawn U(low, high)
                                                     per turn: the wider, the less certain the stop frame
overshoot_prob        per turn          0.25         holds the turn key one frame too long: an
                                                     unforeseeable extra frame per overshoot
pause_prob            per straight fr.  0.012        starts a pause (an unforeseeable left key)
pause_frames          frames            2, 4, 6      pause lengths, drawn uniformly: the end of a pause
                                                     is uncertain at its odd frames
initial_pause         frames            2,4,6,8      the pause every drive starts with (drawn per
                                                     sequence, ``OperatorSettings.initial_pause``)
initial_pause_prior   frames            the draw's   the lengths it was drawn from (for the public
                                        lengths      predictor; empty: known to be ``initial_pause``)
reverse_prob          per straight fr.  0.004        a mistaken 1-frame reverse: unforeseeable
margin                m                 0.18         planning clearance beyond the body radius
follow_margin         m                 0.10         clearance to skip ahead to a later waypoint
goal_radius           m                 0.2          the drive ends this close to the goal
===================== ================= ============ ===================================================

What can be known of a key before it is pressed (:class:`Decision`, one per frame, as
probabilities over the four commands): ``full`` is its distribution given the operator's
whole state (the perceived pose, the plan, the turn with its drawn tolerance and overshoot,
the queued keys of a pause): only the draws made at this frame are left, a pause starting
or a mistaken reverse on a straight frame. ``public`` is its distribution given the state
without the private draws a predictor cannot see before they act (a turn's tolerance and
overshoot, a pause's length): their posterior given everything seen so far (the turn went
on past these bearing errors, the pause pressed this many frames) is integrated exactly
(:meth:`Turn.go_on_probability`, :meth:`PauseRun.go_on`). Sensor data (LIDAR, EKF) are the
true trajectory plus noise independent of those draws, so no predictor from them can beat
``public``: it is a ceiling (see ``benchmarks/predictability.py``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from snnmap.data.arena import Arena
from snnmap.data.bounds import Bound, Rule, bounded, bounds, check_fields, check_rules, parse_changes
from snnmap.data.geometry import clearance, path_clearance, wrap_angle
from snnmap.data.rover import COMMANDS, FORWARD, LEFT, REVERSE, RIGHT, RoverSpec
from snnmap.errors import SnnmapError


class NoPathError(RuntimeError):
    """No path keeps the clearance from the start to the goal (:func:`plan_path`)."""


def plan_path(arena: Arena, start: np.ndarray, goal: np.ndarray, margin: float) -> np.ndarray:
    """Shortest path ``[K, 2]`` from ``start`` to ``goal`` (start excluded, goal last).

    ``margin`` is the required clearance from walls and room boundary. Moves that leave
    the start may use less (the start's own clearance) so that a rover that strayed close
    to a wall can still plan its way out. Raises :class:`NoPathError` when no path exists.
    """
    walls = arena.wall_segments()
    start = np.asarray(start, dtype=float)[:2]
    goal = np.asarray(goal, dtype=float)[:2]
    a, b = walls[:, 0:2], walls[:, 2:4]
    u = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)
    c = 1.05 * margin
    corners = np.concatenate([a - c * u + c * n, a - c * u - c * n, b + c * u + c * n, b + c * u - c * n])
    keep = arena.inside(corners, margin) & (clearance(corners, walls) >= margin)
    nodes = np.concatenate([start[None], goal[None], corners[keep]])
    i, j = np.triu_indices(len(nodes), k=1)
    free = path_clearance(nodes[i], nodes[j], walls)
    start_margin = min(margin, float(clearance(start, walls)) - 1e-3)
    need = np.where(i == 0, start_margin, margin * (1 - 1e-9))
    inside = arena.inside(nodes, margin)
    ok = (free >= need) & inside[j] & ((i == 0) | inside[i])
    weights = np.linalg.norm(nodes[i] - nodes[j], axis=1)
    graph = csr_matrix((weights[ok] + 1e-12, (i[ok], j[ok])), shape=(len(nodes), len(nodes)))
    dist, pred = shortest_path(graph, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        raise NoPathError(f"no path to the goal in arena {arena.name!r} from {start.round(3).tolist()}")
    path, node = [], 1
    while node != 0:
        path.append(nodes[node])
        node = pred[node]
    return np.array(path[::-1])


REACTION = Bound(0, 5, "frames", integer=True)
ANTICIPATION = Bound(0.5, 2.0)
PAUSE = Bound(0, 100, "frames", integer=True, even=True)
PROBABILITY = Bound(0.0, 1.0)
LISTED = (1, 16)


@dataclass(frozen=True)
class OperatorProfile:
    """One operator's habits (angles in radians, probabilities per frame); the fields, their
    units and what they do to predictability are listed in the module doc.

    Each field's range is its ``bound`` metadata and :data:`PROFILE_RULES` relate fields;
    construction refuses anything else with a one-line SnnmapError.
    """

    reaction_frames: int = field(default=1, metadata=bounded(REACTION))
    anticipation: float = field(default=0.8, metadata=bounded(ANTICIPATION))
    start_tolerance: float = field(default=math.radians(20.0), metadata=bounded(Bound(0.01, 0.6, "rad")))
    stop_tolerance: tuple[float, float] = field(default=(math.radians(3.0), math.radians(10.0)),
                                                metadata=bounded(Bound(0.0, 1.5, "rad", count=(2, 2), ordered=True)))
    overshoot_prob: float = field(default=0.25, metadata=bounded(PROBABILITY))
    pause_prob: float = field(default=0.012, metadata=bounded(PROBABILITY))
    pause_frames: tuple[int, ...] = field(default=(2, 4, 6), metadata=bounded(dataclasses.replace(PAUSE, low=2, high=20, count=LISTED)))
    initial_pause: int = field(default=2, metadata=bounded(PAUSE))
    initial_pause_prior: tuple[int, ...] = field(default=(), metadata=bounded(dataclasses.replace(PAUSE, count=(0, LISTED[1]))))
    reverse_prob: float = field(default=0.004, metadata=bounded(PROBABILITY))
    margin: float = field(default=0.18, metadata=bounded(Bound(0.1, 0.4, "m")))
    follow_margin: float = field(default=0.10, metadata=bounded(Bound(0.1, 0.4, "m")))
    goal_radius: float = field(default=0.2, metadata=bounded(Bound(0.02, 1.0, "m")))

    def __post_init__(self) -> None:
        check_fields(self, "--operator")
        check_rules(self, PROFILE_RULES, lambda name: ("--operator", getattr(self, name)))


PROFILE_RULES: tuple[Rule, ...] = (
    Rule("pause_prob + reverse_prob", ("pause_prob", "reverse_prob"), lambda p: p.pause_prob + p.reverse_prob, PROBABILITY,
         "both are drawn on the same straight frames"),
    Rule("margin - follow_margin", ("margin", "follow_margin"), lambda p: p.margin - p.follow_margin, Bound(0.0, math.inf, "m"),
         "the operator skips ahead only where a move keeps follow_margin, which a plan with a smaller margin does not"),
)


@dataclass(frozen=True)
class OperatorSettings:
    """The operators a dataset draws from: fixed ``habits`` plus three per-sequence draws
    (reaction delay, anticipation, initial pause; in that order from the drive stream).

    Ranges as for :class:`OperatorProfile`, plus :data:`SETTINGS_RULES`.
    """

    habits: OperatorProfile = field(default_factory=OperatorProfile)
    reaction_frames: tuple[int, ...] = field(default=(1, 2), metadata=bounded(dataclasses.replace(REACTION, count=LISTED)))
    reaction_weights: tuple[float, ...] = field(default=(0.6, 0.4), metadata=bounded(dataclasses.replace(PROBABILITY, count=LISTED)))
    anticipation: tuple[float, float] = field(default=(0.6, 1.0), metadata=bounded(dataclasses.replace(ANTICIPATION, count=(2, 2), ordered=True)))
    initial_pause: tuple[int, ...] = field(default=(2, 4, 6, 8), metadata=bounded(dataclasses.replace(PAUSE, count=LISTED)))

    def __post_init__(self) -> None:
        check_fields(self, "--operator")
        check_rules(self, SETTINGS_RULES, lambda name: ("--operator", getattr(self, name)))

    def values(self) -> dict[str, object]:
        """Every setting by name: the habits', then these settings' own (which the per-sequence
        draw puts in place of the habits' reaction_frames, anticipation and initial_pause)."""
        values = {f.name: getattr(self.habits, f.name) for f in dataclasses.fields(OperatorProfile)}
        return {**values, **{f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "habits"}}

    def replace(self, **changes) -> OperatorSettings:
        """A copy with settings changed by name (see :meth:`values`)."""
        unknown = sorted(set(changes) - set(self.values()))
        if unknown:
            raise SnnmapError(f"unknown operator setting {unknown[0]!r}")
        own = {f.name for f in dataclasses.fields(self)} - {"habits"}
        habits = dataclasses.replace(self.habits, **{k: v for k, v in changes.items() if k not in own})
        return dataclasses.replace(self, habits=habits, **{k: v for k, v in changes.items() if k in own})

    def parse(self, items: list[str]) -> OperatorSettings:
        """A copy with ``FIELD=VALUE`` changes (the command line's ``--operator``): a number, or
        comma-separated numbers for a tuple field; angles in radians, as the fields are."""
        settable = {name: bound for name, bound in {**bounds(OperatorProfile), **bounds(OperatorSettings)}.items() if name not in FIXED}
        return self.replace(**parse_changes("--operator", items, settable, FIXED))

    def draw(self, rng: np.random.Generator) -> OperatorProfile:
        """One sequence's operator: the habits with its reaction delay, anticipation and initial pause."""
        return dataclasses.replace(
            self.habits,
            reaction_frames=int(rng.choice(self.reaction_frames, p=self.reaction_weights)),
            anticipation=float(rng.uniform(*self.anticipation)),
            initial_pause=int(rng.choice(self.initial_pause)),
            initial_pause_prior=tuple(self.initial_pause),
        )


SETTINGS_RULES: tuple[Rule, ...] = (
    Rule("len(reaction_weights) - len(reaction_frames)", ("reaction_frames", "reaction_weights"),
         lambda s: len(s.reaction_weights) - len(s.reaction_frames), Bound(0, 0),
         "give one weight per reaction_frames value, e.g. --operator reaction_frames=3 --operator reaction_weights=1"),
    Rule("sum(reaction_weights)", ("reaction_weights",), lambda s: round(sum(s.reaction_weights), 9), Bound(1, 1),
         "the weights are the probabilities of the reaction_frames values"),
)
FIXED: dict[str, str] = {"initial_pause_prior": "every sequence sets it to the initial_pause lengths; set --operator initial_pause"}


def one_hot(command: tuple[int, int]) -> np.ndarray:
    """The distribution over :data:`COMMANDS` that is certain of ``command``."""
    out = np.zeros(len(COMMANDS))
    out[COMMANDS.index(command)] = 1.0
    return out


@dataclass(frozen=True)
class Decision:
    """One frame's key and what could be known of it beforehand.

    ``full`` and ``public`` are probabilities over :data:`COMMANDS` (forward, left, right,
    reverse) given the operator's full state and given its public state (module doc).
    """

    command: tuple[int, int]
    perceived: np.ndarray  # [3] the pose the operator decided from: x, y (m), theta (rad)
    full: np.ndarray  # [4]
    public: np.ndarray  # [4]


def pause_key(frame: int) -> tuple[int, int]:
    """The key of frame ``frame`` (1-based) of a pause: left, right, left, ..."""
    return LEFT if frame % 2 else RIGHT


@dataclass
class PauseRun:
    """A pause as a predictor that saw it start knows it: the lengths it was drawn from
    (uniformly) and the frames pressed so far."""

    prior: tuple[int, ...]
    frames: int = 0

    def go_on(self) -> float:
        """P(the pause presses another frame | it has pressed ``frames``)."""
        alive = [n for n in self.prior if n >= self.frames]
        return sum(n > self.frames for n in alive) / len(alive) if alive else 0.0

    def mix(self, otherwise: np.ndarray) -> np.ndarray:
        """The distribution of the next key: the pause's next key, or ``otherwise`` if it has ended."""
        go = self.go_on()
        return go * one_hot(pause_key(self.frames + 1)) + (1.0 - go) * otherwise


@dataclass
class Turn:
    """A turn in place: its direction, its private draws (``tolerance``, ``overshoot``: one
    frame too many is still to come) and the bearing errors it has turned past."""

    direction: int
    tolerance: float
    overshoot: bool
    seen: list[tuple[float, bool]] = field(default_factory=list)  # (|error|, sign flipped) per frame it went on

    @property
    def key(self) -> tuple[int, int]:
        return LEFT if self.direction > 0 else RIGHT

    def done(self, error: float) -> bool:
        """The stop rule: under the tolerance, or past the target (sign changed)."""
        return abs(error) < self.tolerance or np.sign(error) != self.direction

    def go_on_probability(self, error: float, profile: OperatorProfile) -> float:
        """P(the turn goes on at ``error`` | it went on past ``seen``), over the prior of the
        private draws: tolerance ~ U(stop_tolerance), overshoot ~ Bernoulli(overshoot_prob).

        Exact: the number of stop events before now is constant between the cut points (the
        seen |errors|), so one midpoint per interval, weighted by its length, integrates it.
        """
        low, high = profile.stop_tolerance
        magnitudes = np.array([a for a, _ in self.seen] + [abs(error)])
        cuts = np.unique(np.clip(np.concatenate([[low, high], magnitudes]), low, high))
        mids, widths = ((cuts[:-1] + cuts[1:]) / 2, np.diff(cuts)) if high > low else (np.array([low]), np.ones(1))
        flips = sum(f for _, f in self.seen)
        before = flips + sum((a < mids) for a, f in self.seen if not f) if self.seen else np.zeros_like(mids)
        now = (np.sign(error) != self.direction) | (abs(error) < mids)
        plain = widths * (1.0 - profile.overshoot_prob) * (before == 0)  # no overshoot: no stop event yet
        spare = widths * profile.overshoot_prob * (before <= 1)  # overshoot: at most one stop event, turned past
        go = plain * ~now + spare * (~now | (before == 0))
        return float(go.sum() / max((plain + spare).sum(), 1e-300))


class Operator:
    """A seeded human driver; call :meth:`decide` (or :meth:`command`) once per frame."""

    def __init__(self, arena: Arena, spec: RoverSpec, profile: OperatorProfile, rng: np.random.Generator):
        self.arena, self.spec, self.profile, self.rng = arena, spec, profile, rng
        self.walls = arena.segments()
        self.goal = np.asarray(arena.goal, dtype=float)
        self.waypoints: np.ndarray | None = None
        self.turn: Turn | None = None
        self.queue: list[tuple[int, int]] = [pause_key(k + 1) for k in range(profile.initial_pause)]
        self.pause = PauseRun(profile.initial_pause_prior or (profile.initial_pause,)) if profile.initial_pause else None
        self.replan = True

    def perceive(self, poses: list[np.ndarray], commands: list[tuple[int, int]]) -> np.ndarray:
        """The pose the operator believes in: delayed, then extrapolated by the keys since."""
        k = len(poses) - 1
        d = min(self.profile.reaction_frames, k)
        x, y, th = (float(v) for v in poses[k - d])
        dt = 0.1 * self.profile.anticipation
        for r, l in commands[len(commands) - d :] if d else []:
            v = self.spec.speed * (r + l) / 2.0
            om = self.spec.turn_rate * (r - l) / 2.0
            mid = th + om * dt / 2.0
            x, y, th = x + v * math.cos(mid) * dt, y + v * math.sin(mid) * dt, th + om * dt
        return np.array([x, y, th])

    def command(self, poses: list[np.ndarray], commands: list[tuple[int, int]]) -> tuple[int, int] | None:
        """The key pressed at this frame, or None when the goal is reached (see :meth:`decide`)."""
        decision = self.decide(poses, commands)
        return None if decision is None else decision.command

    def decide(self, poses: list[np.ndarray], commands: list[tuple[int, int]]) -> Decision | None:
        """This frame's :class:`Decision`, or None when the goal is reached.

        ``poses`` are the true poses of all frames so far (the last is now) and
        ``commands`` the keys of all earlier frames.
        """
        perceived = self.perceive(poses, commands)
        pos, heading = perceived[:2], float(perceived[2])
        if np.linalg.norm(pos - self.goal) < self.profile.goal_radius:
            return None
        pause = self.pause
        if self.queue:
            key = self.queue.pop(0)
            full = one_hot(key)
            public = full if pause is None else pause.mix(self._rule(pos, heading))
        else:
            self.pause = None  # over, whatever a predictor thought: the rule acts again (and may start one)
            key, full, public = self._act(pos, heading)
            public = public if pause is None else pause.mix(public)
        if self.pause is not None:
            self.pause.frames += 1
        return Decision(key, perceived, full, public)

    def _act(self, pos: np.ndarray, heading: float) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
        """The rule with an empty queue: (key, full-state and public distributions); draws and updates."""
        prof, rng = self.profile, self.rng
        if self.replan or self.waypoints is None:
            self.waypoints = plan_path(self.arena, pos, self.goal, self.spec.body_radius + prof.margin)
            self.replan = False
        self.waypoints, target = self._aim(pos, self.waypoints)
        error = self._bearing_error(pos, heading, target)
        if self.turn is not None:
            turn, straight = self.turn, self._straight(pos, heading)
            go = turn.go_on_probability(error, prof)
            public = go * one_hot(turn.key) + (1.0 - go) * straight
            done = turn.done(error)
            if done and turn.overshoot:
                turn.overshoot, done = False, False
            if not done:
                turn.seen.append((abs(error), bool(np.sign(error) != turn.direction)))
                return turn.key, one_hot(turn.key), public
            self.turn = None
            full = straight
        elif abs(error) > prof.start_tolerance:
            self.turn = Turn(1 if error > 0 else -1, float(rng.uniform(*prof.stop_tolerance)), bool(rng.random() < prof.overshoot_prob))
            return self.turn.key, one_hot(self.turn.key), one_hot(self.turn.key)
        else:
            full = public = self._straight(pos, heading)
        return self._drive_straight(pos, heading), full, public

    def _drive_straight(self, pos: np.ndarray, heading: float) -> tuple[int, int]:
        """Forward, or back off a wall ahead, or (drawn) start a pause or a mistaken reverse."""
        prof = self.profile
        if self._blocked(pos, heading, +1):
            self.queue = [REVERSE]
            self.replan = True
            return REVERSE
        draw = self.rng.random()
        if draw < prof.pause_prob:
            n = int(self.rng.choice(prof.pause_frames))
            self.queue = [pause_key(k + 1) for k in range(1, n)]
            self.pause = PauseRun(tuple(prof.pause_frames))  # decide counts this first frame
            return pause_key(1)
        if draw < prof.pause_prob + prof.reverse_prob and not self._blocked(pos, heading, -1):
            return REVERSE
        return FORWARD

    def _straight(self, pos: np.ndarray, heading: float) -> np.ndarray:
        """The distribution of :meth:`_drive_straight`'s key before its draw."""
        if self._blocked(pos, heading, +1):
            return one_hot(REVERSE)
        prof = self.profile
        back = 0.0 if self._blocked(pos, heading, -1) else prof.reverse_prob
        return prof.pause_prob * one_hot(LEFT) + back * one_hot(REVERSE) + (1.0 - prof.pause_prob - back) * one_hot(FORWARD)

    def _rule(self, pos: np.ndarray, heading: float) -> np.ndarray:
        """What :meth:`_act` would give as public distribution now, not turning, without acting."""
        waypoints = self.waypoints
        if self.replan or waypoints is None:
            waypoints = plan_path(self.arena, pos, self.goal, self.spec.body_radius + self.profile.margin)
        error = self._bearing_error(pos, heading, self._aim(pos, waypoints)[1])
        if abs(error) > self.profile.start_tolerance:
            return one_hot(LEFT if error > 0 else RIGHT)
        return self._straight(pos, heading)

    def _aim(self, pos: np.ndarray, waypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(remaining waypoints, the one to head for): :meth:`_target`, re-planned when it is hidden."""
        waypoints, target = self._target(pos, waypoints)
        if target is None:
            waypoints = plan_path(self.arena, pos, self.goal, self.spec.body_radius + self.profile.margin)
            target = waypoints[0]
        return waypoints, target

    @staticmethod
    def _bearing_error(pos: np.ndarray, heading: float, target: np.ndarray) -> float:
        return float(wrap_angle(math.atan2(target[1] - pos[1], target[0] - pos[0]) - heading))

    def _target(self, pos: np.ndarray, wps: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Advance to the furthest waypoint in clear view; target None if even the next is hidden.

        Advancing needs ``follow_margin`` of clearance, keeping the current waypoint only
        3 cm (hysteresis: a waypoint that just came into view is not dropped again).
        """
        free = path_clearance(np.broadcast_to(pos, wps.shape), wps, self.walls)
        close = np.linalg.norm(wps - pos, axis=1) < 0.12
        ahead = np.flatnonzero((free >= self.spec.body_radius + self.profile.follow_margin) | close)
        if ahead.size:
            wps = wps[ahead[-1] :]
        elif free[0] < self.spec.body_radius + 0.03:
            return wps, None
        return wps, wps[0]

    def _blocked(self, pos: np.ndarray, heading: float, direction: int) -> bool:
        """True if moving 4-16 cm along ``direction`` * heading comes within 4 cm of a wall."""
        s = direction * np.array([0.04, 0.08, 0.12, 0.16])
        ahead = pos + s[:, None] * np.array([math.cos(heading), math.sin(heading)])
        return bool(clearance(ahead, self.walls).min() < self.spec.body_radius + 0.04)
