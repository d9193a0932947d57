"""Rover kinematics, the operator's driving and the EKF."""

import math

import numpy as np
import pytest

from snnmap.data.arena import ARENAS, CONFIGURATIONS, configuration_for, get_arena
from snnmap.data.ekf import dead_reckoning, odometry
from snnmap.data.generate import GeneratorSettings, _streams, simulate_drive
from snnmap.data.geometry import clearance, path_clearance
from snnmap.data.operator import plan_path
from snnmap.data.rover import COMMANDS, FORWARD, LEFT, RIGHT, RoverSpec, RoverState, RoverVariation, drive
from snnmap.errors import SnnmapError

SPEC = RoverSpec()
SETTINGS = GeneratorSettings()


def test_rover_figures_and_kinematics():
    assert SPEC.speed == pytest.approx(0.033 * 2 * math.pi) and SPEC.turn_rate == pytest.approx(2 * SPEC.speed / 0.16)
    lagged = 1.0 - SPEC.motor_tau * (1 - math.exp(-1.0 / SPEC.motor_tau))  # first-order motor lag from rest
    rng = np.random.default_rng(0)
    state, motion = drive(SPEC, RoverVariation(), RoverState(0.0, 0.0, 0.0), FORWARD, 1.0, rng)
    assert state.x == pytest.approx(SPEC.speed * lagged, rel=0.01) and abs(state.y) < 1e-9
    assert motion.poses.shape == (100, 3) and motion.wheels.shape == (100, 2)  # 100 Hz physics
    state, _ = drive(SPEC, RoverVariation(), RoverState(0.0, 0.0, 0.0), LEFT, 1.0, rng)
    assert state.theta == pytest.approx(SPEC.turn_rate * lagged, rel=0.01) and math.hypot(state.x, state.y) < 1e-9
    state, _ = drive(SPEC, RoverVariation(), RoverState(0.0, 0.0, 0.0), RIGHT, 1.0, rng)
    assert state.theta < 0


def test_rover_settings_set_the_turn_rate_and_refuse_bad_values(tmp_path, capsys):
    from snnmap.cli import main
    from snnmap.data import load_dataset

    slow = SPEC.parse(["track=0.48"])  # the effective track: a third of the turn rate, the same straight speed
    assert slow.turn_rate == pytest.approx(SPEC.turn_rate / 3) and slow.speed == SPEC.speed and slow.body_radius == SPEC.body_radius
    turned = [drive(spec, RoverVariation(), RoverState(0.0, 0.0, 0.0), LEFT, 1.0, np.random.default_rng(0))[0].theta for spec in (SPEC, slow)]
    assert turned[1] == pytest.approx(turned[0] / 3, rel=1e-6)
    assert GeneratorSettings().to_dict()["rover"]["track"] == 0.16  # the default is unchanged
    for bad, match in (("track=0", "--rover track=0 is out of range"), ("track=-1", "--rover track=-1 is out of range"),
                       ("track=nan", "--rover track=nan is not a finite number"), ("track=x", "--rover track=x is not a number"),
                       ("nope=1", "--rover takes FIELD=VALUE"), ("track", "--rover takes FIELD=VALUE")):
        with pytest.raises(SnnmapError, match=match):
            SPEC.parse([bad])
    out = tmp_path / "data"
    assert main(["data", "generate", "-o", str(out), "--sequences", "1", "--rover", "track=0.48", "--operator", "pause_prob=0"]) == 0
    assert "rover track=0.48, operator pause_prob=0" in capsys.readouterr().out
    assert load_dataset(out).generator["settings"]["rover"]["track"] == 0.48  # in the manifest
    assert main(["data", "generate", "-o", str(tmp_path / "bad"), "--rover", "track=0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snnmap: error: ") and "--rover track=0 is out of range: expected a number in [0.04, 2] (m)" in err and err.count("\n") == 1
    assert not (tmp_path / "bad").exists()


def test_configurations_are_six_and_balanced():
    assert len(CONFIGURATIONS) == 6
    assert {n.split("-")[0] for n in CONFIGURATIONS} == {"straight", "angled"}
    counts = np.unique([configuration_for(i) for i in range(38)], return_counts=True)[1]
    assert sorted(counts.tolist()) == [6, 6, 6, 6, 7, 7]
    with pytest.raises(SnnmapError, match="unknown wall configuration"):
        get_arena("nope")


@pytest.mark.parametrize("name", CONFIGURATIONS)
def test_plan_goes_round_the_walls(name):
    arena = ARENAS[name]
    margin = SPEC.body_radius + 0.18
    path = plan_path(arena, np.array(arena.start), np.array(arena.goal), margin)
    assert np.allclose(path[-1], arena.goal)
    legs = np.concatenate([[arena.start], path])
    assert (path_clearance(legs[:-1], legs[1:], arena.wall_segments()) >= margin - 1e-6).all()
    assert len(path) >= 2  # the straight line is blocked in every configuration


@pytest.mark.parametrize("name", CONFIGURATIONS)
def test_operator_reaches_goal_without_touching_walls(name):
    arena = ARENAS[name]
    for seed in range(3):
        run = simulate_drive(arena, SETTINGS, _streams(seed, 17))
        assert run.reached_goal
        assert 120 <= len(run.times) <= 400
        assert np.linalg.norm(run.truth[-1, :2] - arena.goal) < 0.35
        assert clearance(run.trajectory[:, :2], arena.segments()).min() > SPEC.body_radius
        commands = {tuple(c) for c in run.commands.tolist()}
        assert commands <= set(COMMANDS) and FORWARD in commands
        reverse = (run.commands == -1).all(axis=1).mean()
        assert reverse < 0.05  # reverse is rare


def test_operator_is_human_like():
    runs = [simulate_drive(ARENAS[configuration_for(i)], SETTINGS, _streams(0, i)) for i in range(6)]
    commands = np.concatenate([r.commands for r in runs])
    turn = commands[:, 0] != commands[:, 1]
    assert 0.05 < turn.mean() < 0.4
    # pauses: alternating left/right keys on consecutive frames
    alternating = sum(int(((r.commands[1:, 0] == -r.commands[:-1, 0]) & (r.commands[1:, 0] != r.commands[1:, 1])).sum()) for r in runs)
    assert alternating >= 6
    # different sequences drive differently
    assert len({len(r.times) for r in runs}) > 3


def test_ekf_beats_odometry_drift():
    for index in range(3):
        run = simulate_drive(ARENAS[configuration_for(index)], SETTINGS, _streams(11, index))
        odo = odometry(SPEC, run.encoder, 1.0 / SPEC.physics_hz)
        start = np.array([*run.arena.start, run.arena.start_heading])
        dr = dead_reckoning(odo, start)
        e_dr = np.hypot(*(dr[:, :2] - run.truth[:, :2]).T)
        e_ekf = np.hypot(*(run.states[:, :2] - run.truth[:, :2]).T)
        assert np.sqrt((e_ekf**2).mean()) < 0.03
        assert np.sqrt((e_ekf**2).mean()) < 0.5 * np.sqrt((e_dr**2).mean())
        assert e_ekf[-1] < e_dr[-1]
        heading = np.abs(np.angle(np.exp(1j * (run.states[:, 4] - run.truth[:, 4]))))
        assert heading.max() < math.radians(8)
        assert np.abs(run.states[:, 2:4] - run.truth[:, 2:4]).max() < 0.05
