"""`snnmap data generate` bounds every --operator and --rover value, and the generator's failures are one-line errors.

Each case of :data:`CASES` goes through the real entry point and must be refused before
anything is simulated or written: exit 2, one line on stderr naming the field, no folder.
"""

from __future__ import annotations

import dataclasses
import shlex

import numpy as np
import pytest

from snnmap.cli import main
from snnmap.data import generate
from snnmap.data.arena import ARENAS, Arena
from snnmap.data.bounds import Bound, bounds
from snnmap.data.ekf import EkfNoise
from snnmap.data.generate import CLEARANCE, GenerationError, GeneratorSettings, simulate_drive, simulate_sequence
from snnmap.data.operator import FIXED, NoPathError, OperatorProfile, OperatorSettings, plan_path
from snnmap.data.rover import RoverSpec
from snnmap.errors import SnnmapError

ROVER = ("wheel_radius", "track", "wheel_speed", "body_radius", "motor_tau", "physics_hz")
OPERATOR = ("reaction_frames", "reaction_weights", "anticipation", "start_tolerance", "stop_tolerance", "overshoot_prob", "pause_prob",
            "pause_frames", "initial_pause", "reverse_prob", "margin", "follow_margin", "goal_radius")
PAIRS = {"anticipation": "0.6,{}", "stop_tolerance": "0.05,{}"}  # a (low, high) range: the bad value goes last
LISTS = {"reaction_frames", "reaction_weights", "pause_frames", "initial_pause"}


def _invalid(flag: str, field: str) -> list[tuple[str, str]]:
    """The values no field takes: NaN, infinities, a huge number, text, nothing."""
    pattern = PAIRS.get(field, "{}")
    listed = field in LISTS or field in PAIRS
    cases = []
    for value, problem in (("nan", "not a finite number"), ("inf", "not a finite number"), ("-inf", "not a finite number"),
                           ("1e300", "out of range"), ("-1e300", "out of range"), ("x", "not a number"), ("", "not a number")):
        shown = pattern.format(value)
        cases.append((f"{flag} {field}={shown}", f"{flag} {field}={shown} {'has a value that is' if listed else 'is'} {problem}"))
    return cases


# (the flags after `snnmap data generate -o OUT --sequences 1`, a fragment of the error line)
CASES: list[tuple[str, str]] = [
    # the tester's five
    ("--operator margin=nan", "--operator margin=nan is not a finite number: expected a number in [0.1, 0.4] (m)"),
    ("--rover body_radius=10", "--rover body_radius=10 is out of range: expected a number in [0.02, 0.25] (m)"),
    ("--operator margin=-1", "--operator margin=-1 is out of range: expected a number in [0.1, 0.4] (m)"),
    ("--operator goal_radius=1e6", "--operator goal_radius=1e6 is out of range: expected a number in [0.02, 1] (m)"),
    ("--rover wheel_speed=1e12", "--rover wheel_speed=1e12 is out of range: expected a number in [0.5, 100] (rad/s)"),
    ("--rover physics_hz=1e9", "--rover physics_hz=1e9 is out of range: expected a number in [10, 10000] (Hz)"),
    # rover: zero, negative, too small, too large
    ("--rover wheel_radius=0", "wheel_radius=0 is out of range"),
    ("--rover wheel_radius=-0.033", "wheel_radius=-0.033 is out of range"),
    ("--rover wheel_radius=0.5", "wheel_radius=0.5 is out of range: expected a number in [0.01, 0.2] (m)"),
    ("--rover track=0", "track=0 is out of range: expected a number in [0.04, 2] (m)"),
    ("--rover track=-0.16", "track=-0.16 is out of range"),
    ("--rover track=0.02", "track=0.02 is out of range"),
    ("--rover track=5", "track=5 is out of range"),
    ("--rover wheel_speed=0", "wheel_speed=0 is out of range"),
    ("--rover wheel_speed=-6.28", "wheel_speed=-6.28 is out of range"),
    ("--rover body_radius=0", "body_radius=0 is out of range"),
    ("--rover body_radius=-0.12", "body_radius=-0.12 is out of range"),
    ("--rover motor_tau=0", "motor_tau=0 is out of range: expected a number in [0.001, 0.2] (s)"),
    ("--rover motor_tau=-0.06", "motor_tau=-0.06 is out of range"),
    ("--rover motor_tau=5", "motor_tau=5 is out of range"),
    ("--rover physics_hz=0", "physics_hz=0 is out of range"),
    ("--rover physics_hz=-100", "physics_hz=-100 is out of range"),
    ("--rover physics_hz=5", "physics_hz=5 is out of range"),
    # rover: fields that do not fit together
    ("--rover wheel_speed=60", "--rover wheel_radius=0.033 and --rover wheel_speed=60: the straight speed wheel_radius x wheel_speed is 1.98 m/s, "
                               "expected a number in [0.1, 1] (m/s)"),
    ("--rover wheel_radius=0.01", "the straight speed wheel_radius x wheel_speed is 0.0628319 m/s"),
    ("--rover wheel_speed=1", "the straight speed wheel_radius x wheel_speed is 0.033 m/s"),
    ("--rover track=2", "and --rover track=2: the in-place turn rate 2 x wheel_radius x wheel_speed / track is 0.207345 rad/s, "
                        "expected a number in [0.4, 6] (rad/s)"),
    ("--rover track=0.04", "the in-place turn rate 2 x wheel_radius x wheel_speed / track is 10.3673 rad/s"),
    ("--rover body_radius=0.25", "--rover body_radius=0.25 and --operator margin=0.18: the planning clearance body_radius + margin is 0.43 m, "
                                 "expected a number in [0, 0.4] (m)"),
    # operator: zero, negative, too small, too large, not an integer, not even, the wrong count
    ("--operator reaction_frames=-1", "reaction_frames=-1 has a value that is out of range: expected 1 to 16 comma-separated integers, each in [0, 5] (frames)"),
    ("--operator reaction_frames=6", "reaction_frames=6 has a value that is out of range"),
    ("--operator reaction_frames=1.5", "reaction_frames=1.5 has a value that is not an integer"),
    ("--operator reaction_frames=1,2,3,4,5,0,1,2,3,4,5,0,1,2,3,4,5", "reaction_frames=1,2,3,4,5,0,1,2,3,4,5,0,1,2,3,4,5 has 17 values"),
    ("--operator reaction_weights=-0.5,1.5", "reaction_weights=-0.5,1.5 has a value that is out of range"),
    ("--operator reaction_weights=2", "reaction_weights=2 has a value that is out of range: expected 1 to 16 comma-separated numbers, each in [0, 1]"),
    ("--operator anticipation=0,1", "anticipation=0,1 has a value that is out of range: expected low,high with low <= high, each in [0.5, 2]"),
    ("--operator anticipation=1", "anticipation=1 has 1 value"),
    ("--operator anticipation=1,0.6", "anticipation=1,0.6 decreases"),
    ("--operator anticipation=0.6,0.8,1", "anticipation=0.6,0.8,1 has 3 values"),
    ("--operator start_tolerance=0", "start_tolerance=0 is out of range: expected a number in [0.01, 0.6] (rad)"),
    ("--operator start_tolerance=-0.35", "start_tolerance=-0.35 is out of range"),
    ("--operator start_tolerance=3", "start_tolerance=3 is out of range"),
    ("--operator stop_tolerance=0.1", "stop_tolerance=0.1 has 1 value: expected low,high with low <= high, each in [0, 1.5] (rad)"),
    ("--operator stop_tolerance=-0.1,0.1", "stop_tolerance=-0.1,0.1 has a value that is out of range"),
    ("--operator stop_tolerance=0.2,0.1", "stop_tolerance=0.2,0.1 decreases"),
    ("--operator stop_tolerance=0.1,3", "stop_tolerance=0.1,3 has a value that is out of range"),
    ("--operator overshoot_prob=-0.1", "overshoot_prob=-0.1 is out of range: expected a number in [0, 1]"),
    ("--operator overshoot_prob=1.5", "overshoot_prob=1.5 is out of range"),
    ("--operator pause_prob=-0.01", "pause_prob=-0.01 is out of range"),
    ("--operator pause_prob=2", "pause_prob=2 is out of range"),
    ("--operator pause_frames=0", "pause_frames=0 has a value that is out of range: expected 1 to 16 comma-separated even integers, each in [2, 20] (frames)"),
    ("--operator pause_frames=-2", "pause_frames=-2 has a value that is out of range"),
    ("--operator pause_frames=3", "pause_frames=3 has a value that is not even"),
    ("--operator pause_frames=2,4.5", "pause_frames=2,4.5 has a value that is not an integer"),
    ("--operator pause_frames=40", "pause_frames=40 has a value that is out of range"),
    ("--operator initial_pause=-2", "initial_pause=-2 has a value that is out of range: expected 1 to 16 comma-separated even integers, each in [0, 100] (frames)"),
    ("--operator initial_pause=1", "initial_pause=1 has a value that is not even"),
    ("--operator initial_pause=200", "initial_pause=200 has a value that is out of range"),
    ("--operator reverse_prob=-0.004", "reverse_prob=-0.004 is out of range"),
    ("--operator reverse_prob=1.5", "reverse_prob=1.5 is out of range"),
    ("--operator margin=0", "margin=0 is out of range"),
    ("--operator margin=0.05", "margin=0.05 is out of range"),
    ("--operator margin=1", "margin=1 is out of range"),
    ("--operator follow_margin=0", "follow_margin=0 is out of range: expected a number in [0.1, 0.4] (m)"),
    ("--operator follow_margin=-0.1", "follow_margin=-0.1 is out of range"),
    ("--operator follow_margin=2", "follow_margin=2 is out of range"),
    ("--operator goal_radius=0", "goal_radius=0 is out of range"),
    ("--operator goal_radius=-0.2", "goal_radius=-0.2 is out of range"),
    ("--operator goal_radius=0.001", "goal_radius=0.001 is out of range"),
    # operator: fields that do not fit together
    ("--operator reaction_frames=3", "--operator reaction_frames=3 and --operator reaction_weights=0.6,0.4: len(reaction_weights) - len(reaction_frames) is 1, "
                                     "expected exactly 0; give one weight per reaction_frames value"),
    ("--operator reaction_weights=0.5,0.4", "--operator reaction_weights=0.5,0.4: sum(reaction_weights) is 0.9, expected exactly 1"),
    ("--operator pause_prob=0.6 --operator reverse_prob=0.6", "--operator pause_prob=0.6 and --operator reverse_prob=0.6: pause_prob + reverse_prob is 1.2, "
                                                             "expected a number in [0, 1]"),
    ("--operator follow_margin=0.3", "--operator margin=0.18 and --operator follow_margin=0.3: margin - follow_margin is -0.12 m, expected a number >= 0 (m)"),
    ("--operator margin=0.3", "--rover body_radius=0.12 and --operator margin=0.3: the planning clearance body_radius + margin is 0.42 m"),
    # fields that cannot be set, and malformed items
    ("--operator initial_pause_prior=2", "--operator initial_pause_prior cannot be set: every sequence sets it to the initial_pause lengths"),
    ("--rover track", "--rover takes FIELD=VALUE with FIELD one of body_radius, motor_tau, physics_hz, track, wheel_radius, wheel_speed, not 'track'"),
    ("--rover nope=1", "--rover takes FIELD=VALUE"),
    ("--operator pause_prob", "--operator takes FIELD=VALUE"),
    ("--operator nope=1", "--operator takes FIELD=VALUE"),
    ("--rover 'track=0.16\n0.2'", "--rover track='0.16\\n0.2' is not a number"),
    ("--operator 'pause_frames=2\n4'", "--operator pause_frames='2\\n4' has a value that is not a number"),
]
CASES += [case for flag, fields in (("--rover", ROVER), ("--operator", OPERATOR)) for field in fields for case in _invalid(flag, field)
          if case[0] not in {argv for argv, _ in CASES}]


def _fields(argv: str) -> list[str]:
    """The field names an argv string sets."""
    words = shlex.split(argv)
    return [item.partition("=")[0] for flag, item in zip(words, words[1:]) if flag in ("--rover", "--operator")]


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if anything is simulated: every refusal comes before the first drive."""

    def simulated(*args, **kwargs):
        raise AssertionError("a drive was simulated before the settings were checked")

    monkeypatch.setattr(generate, "simulate_drive", simulated)


@pytest.mark.parametrize(("argv", "fragment"), CASES, ids=[argv for argv, _ in CASES])
def test_bad_settings_are_one_line_errors_before_any_drive(argv, fragment, tmp_path, capsys, no_simulation):
    out = tmp_path / "data"
    assert main(["data", "generate", "-o", str(out), "--sequences", "1", *shlex.split(argv)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and captured.err.endswith("\n")
    line = captured.err.rstrip("\n")
    assert line.startswith("snnmap: error: ") and fragment in line and "Traceback" not in line
    assert all(name in line for name in _fields(argv))
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_tester_cases_read_exactly(tmp_path, capsys, no_simulation):
    assert main(["data", "generate", "-o", str(tmp_path / "x"), "--sequences", "1", "--rover", "physics_hz=1e9"]) == 2
    assert capsys.readouterr().err == "snnmap: error: --rover physics_hz=1e9 is out of range: expected a number in [10, 10000] (Hz)\n"


def test_cases_cover_every_field_and_every_field_is_bounded():
    assert len(CASES) >= 80 and len({argv for argv, _ in CASES}) == len(CASES)
    named = {name for argv, _ in CASES for name in _fields(argv)}
    assert set(bounds(RoverSpec)) == {f.name for f in dataclasses.fields(RoverSpec)} == set(ROVER) <= named
    settable = {**bounds(OperatorProfile), **bounds(OperatorSettings)}
    assert set(settable) == {f.name for f in dataclasses.fields(OperatorProfile)} | {f.name for f in dataclasses.fields(OperatorSettings)} - {"habits"}
    assert set(settable) - set(FIXED) == set(OPERATOR) <= named and set(FIXED) <= named


def test_bounds_take_their_edges_and_the_defaults():
    edges = ["wheel_radius=0.2", "wheel_speed=5", "track=2", "body_radius=0.02", "motor_tau=0.2", "physics_hz=10000"]
    assert RoverSpec().parse(edges).physics_hz == 10000.0
    assert RoverSpec().parse(["motor_tau=0.001", "physics_hz=10", "body_radius=0.25", "track=0.04", "wheel_speed=3.04"]).motor_tau == 0.001
    changed = OperatorSettings().parse(["reaction_frames=0,5", "reaction_weights=0.5,0.5", "anticipation=0.5,2", "start_tolerance=0.6",
                                        "stop_tolerance=0,1.5", "overshoot_prob=1", "pause_prob=0", "reverse_prob=1", "pause_frames=2,20",
                                        "initial_pause=0,100", "margin=0.1", "follow_margin=0.1", "goal_radius=1"])
    assert changed.reaction_frames == (0, 5) and changed.habits.reverse_prob == 1.0 and changed.initial_pause == (0, 100)
    assert GeneratorSettings(rover=RoverSpec(body_radius=0.02), operator=OperatorSettings().replace(margin=0.38)).operator.habits.margin == 0.38
    assert Bound(0, 1).problem(True) == "is not a number" and Bound(0, 1, count=(1, 2)).problem(0.5) == "is not a list"


def test_python_callers_get_the_same_refusals():
    with pytest.raises(SnnmapError, match=r"--rover track=0 is out of range: expected a number in \[0.04, 2\] \(m\)"):
        RoverSpec(track=0)
    with pytest.raises(SnnmapError, match="--rover physics_hz=1e\\+09 is out of range"):
        RoverSpec(physics_hz=1e9)
    with pytest.raises(SnnmapError, match="--operator overshoot_prob=nan is not a finite number"):
        OperatorProfile(overshoot_prob=float("nan"))
    with pytest.raises(SnnmapError, match="--operator initial_pause=3 has a value that is not even"):
        OperatorSettings(initial_pause=(3,))
    with pytest.raises(SnnmapError, match="the planning clearance body_radius \\+ margin is 0.45 m"):
        GeneratorSettings(rover=RoverSpec(body_radius=0.25), operator=OperatorSettings().replace(margin=0.2))


def test_the_clearance_limit_fits_every_arena():
    for arena in ARENAS.values():
        assert len(plan_path(arena, np.array(arena.start), np.array(arena.goal), CLEARANCE)) >= 2
    with pytest.raises(NoPathError):
        plan_path(ARENAS["straight-staggered"], np.array((2.0, 0.55)), np.array((2.0, 3.35)), 0.5)


def _generate(tmp_path, capsys, *flags: str) -> tuple[str, object]:
    """Run one sequence through the CLI and return its one error line (checking nothing is left on disk)."""
    out = tmp_path / "nested" / "folder" / "data"
    assert main(["data", "generate", "-o", str(out), "--sequences", "1", *flags]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and captured.err.startswith("snnmap: error: ") and "Traceback" not in captured.err
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor the folders made for it
    return captured.err.rstrip("\n"), out


def test_a_drive_that_pauses_too_often_names_pause_prob(tmp_path, capsys):
    line, _ = _generate(tmp_path, capsys, "--operator", "pause_prob=0.9")
    assert line.startswith("snnmap: error: sequence 0 (seed 0): the drive in arena straight-center did not reach the goal in 600 frames: it ended ")
    assert "pausing" in line and line.endswith("it paused too often: lower --operator pause_prob (0.9), pause_frames or initial_pause")


def test_a_drive_that_keeps_reversing_names_reverse_prob(tmp_path, capsys):
    line, _ = _generate(tmp_path, capsys, "--operator", "reverse_prob=0.9")
    assert "did not reach the goal in 600 frames" in line and "it kept reversing or backing off walls: lower --operator reverse_prob (0.9)" in line


def test_a_drive_that_keeps_turning_names_the_turn_settings(tmp_path, capsys):
    line, _ = _generate(tmp_path, capsys, "--rover", "wheel_speed=14.5", "--operator", "overshoot_prob=1")
    assert "did not reach the goal in 600 frames" in line
    assert "it kept turning to and fro: lower --operator overshoot_prob" in line and "(it turns at 5.98 rad/s)" in line


def test_no_path_no_frames_and_a_numerical_failure_say_what_to_change():
    settings = GeneratorSettings()
    streams = generate._streams(0, 0)
    closed = Arena("closed", ((0.0, 2.0, 4.0, 2.0),))
    with pytest.raises(GenerationError, match="no path to the goal in arena closed from .*: the rover \\(--rover body_radius 0.12 m, "
                                              "plus --operator margin 0.18 m\\) does not fit between the walls there; lower --rover body_radius or --operator margin"):
        simulate_drive(closed, settings, streams)
    there = Arena("there", ((0.5, 1.0, 1.0, 1.0),), start=(2.0, 3.3))
    with pytest.raises(GenerationError, match="has no frames: the rover starts 0.\\d\\d m from the goal, within --operator goal_radius 0.2 m"):
        simulate_drive(there, settings, generate._streams(0, 0))
    exact = dataclasses.replace(settings, ekf=EkfNoise(scan_match_xy=0.0, scan_match_theta=0.0, initial_xy=0.0, initial_theta=0.0))
    with pytest.raises(GenerationError, match="sequence 0 \\(seed 0\\): the state estimate \\(EKF\\) of the drive in arena straight-center "
                                              "broke down numerically \\(Singular matrix\\)"):
        simulate_sequence(0, 0, exact)
    with pytest.raises(SnnmapError, match="max_frames must be a positive integer, not 0"):
        simulate_drive(ARENAS["straight-center"], settings, generate._streams(0, 0), max_frames=0)
    assert issubclass(GenerationError, SnnmapError) and issubclass(GenerationError, RuntimeError)
