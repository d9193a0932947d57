"""What can be known of the operator's keys: its per-frame distributions and the predictability ceiling."""

import dataclasses
import math

import numpy as np
import pytest

from snnmap.data import load_dataset, write_dataset
from snnmap.data.arena import ARENAS, configuration_for
from snnmap.data.generate import GeneratorSettings, _streams, simulate_drive, simulate_sequence
from snnmap.data.operator import OperatorProfile, OperatorSettings, PauseRun, Turn
from snnmap.data.rover import COMMANDS, FORWARD, LEFT, REVERSE, RIGHT
from snnmap.errors import SnnmapError
from snnmap.training.ceiling import FRAME_KINDS, breakdown_table, expectation, frame_kinds, operator_predictions, score, score_table

PROFILE = OperatorProfile()
DETERMINISTIC = OperatorSettings().replace(overshoot_prob=0.0, pause_prob=0.0, reverse_prob=0.0, initial_pause=(4,),
                                           stop_tolerance=(math.radians(6.5), math.radians(6.5)))


def _drives(settings: GeneratorSettings, count: int = 6):
    return [simulate_drive(ARENAS[configuration_for(i)], settings, _streams(0, i)) for i in range(count)]


def _pressed(run) -> np.ndarray:
    return np.array([COMMANDS.index(tuple(c)) for c in run.commands.tolist()])


@pytest.fixture(scope="module")
def drives():
    return _drives(GeneratorSettings())


def test_every_key_pressed_was_possible_and_the_distributions_are_calibrated(drives):
    for run in drives:
        rows = np.arange(len(run.commands))
        for odds in (run.odds_full, run.odds_public):
            assert np.allclose(odds.sum(axis=1), 1.0) and (odds >= 0).all()
            assert (odds[rows, _pressed(run)] > 0).all()
    pressed = np.concatenate([np.eye(4)[_pressed(r)] for r in drives])
    for key in ("odds_full", "odds_public"):
        odds = np.concatenate([getattr(r, key) for r in drives])
        spread = np.sqrt((odds * (1 - odds)).sum(axis=0)) + 1e-9  # the count's standard deviation if the odds are right
        assert (np.abs(pressed.sum(axis=0) - odds.sum(axis=0)) < 4 * spread + 1).all(), key
    full, public = (score(k, [expectation(getattr(r, k)) for r in drives], [r.commands for r in drives]) for k in ("odds_full", "odds_public"))
    assert full.error_rate < public.error_rate < 0.05 and full.mse < public.mse


def test_a_deterministic_operator_is_known_exactly_from_its_public_state():
    for run in _drives(GeneratorSettings(operator=DETERMINISTIC), 3):
        rows = np.arange(len(run.commands))
        assert np.array_equal(run.odds_public, run.odds_full) and (run.odds_public[rows, _pressed(run)] == 1).all()


def test_the_turn_posterior_matches_sampled_private_draws():
    rng = np.random.default_rng(0)
    errors = [math.radians(e) for e in (25.0, 11.0, 7.5, 5.0, 2.0, -1.0)]  # a left turn closing on its target
    low, high = PROFILE.stop_tolerance
    tolerance, overshoot = rng.uniform(low, high, 200_000), rng.random(200_000) < PROFILE.overshoot_prob
    alive = np.ones(len(tolerance), bool)
    turn = Turn(1, math.nan, False)
    for error in errors[1:]:
        done = (abs(error) < tolerance) | (error <= 0)
        goes = ~done | overshoot
        overshoot &= ~done
        sampled = goes[alive].mean()
        assert turn.go_on_probability(error, PROFILE) == pytest.approx(sampled, abs=0.006)
        alive &= goes
        if not alive.any():
            break
        turn.seen.append((abs(error), error <= 0))


def test_a_pause_ends_only_at_an_even_frame():
    run = PauseRun((2, 4, 6))
    odds = []
    for frames in range(7):
        run.frames = frames
        odds.append(run.go_on())
    assert odds == pytest.approx([1, 1, 2 / 3, 1, 1 / 2, 1, 0])
    run.frames = 2
    assert run.mix(np.eye(4)[0]) == pytest.approx(np.eye(4)[COMMANDS.index(LEFT)] * 2 / 3 + np.eye(4)[0] / 3)
    run.frames = 1
    assert run.mix(np.eye(4)[0]) == pytest.approx(np.eye(4)[COMMANDS.index(RIGHT)])


def test_operator_settings_route_changes_and_refuse_bad_values():
    changed = OperatorSettings().replace(pause_prob=0.0, reaction_frames=(3,), reaction_weights=(1.0,))
    assert changed.habits.pause_prob == 0.0 and changed.reaction_frames == (3,)
    assert changed.draw(np.random.default_rng(0)).reaction_frames == 3
    assert GeneratorSettings(operator=changed).to_dict()["operator"]["habits"]["pause_prob"] == 0.0
    with pytest.raises(SnnmapError, match="unknown operator setting 'nope'"):
        OperatorSettings().replace(nope=1)
    with pytest.raises(SnnmapError, match="overshoot_prob"):
        OperatorSettings().replace(overshoot_prob=1.5)
    with pytest.raises(SnnmapError, match="stop_tolerance=0.1 has 1 value: expected low,high with low <= high"):
        OperatorSettings().parse(["stop_tolerance=0.1"])
    with pytest.raises(SnnmapError, match="reaction_weights"):
        OperatorSettings(reaction_frames=(1, 2), reaction_weights=(1.0,))


def test_scores_of_the_operator_predictors_and_always_forward(tmp_path):
    made = [simulate_sequence(i, seed=1) for i in range(2)]
    loaded = list(load_dataset(write_dataset(made, tmp_path / "data")))
    predictions = operator_predictions(loaded)
    table = score_table(predictions, loaded).set_index("predictor")
    labels = np.concatenate([s.commands for s in loaded]).astype(float)
    forward, public = table.loc["always forward"], table.loc["operator, public state (ceiling)"]
    assert forward["mse"] == pytest.approx(((1 - labels) ** 2).mean()) and forward["error_rate"] == pytest.approx((labels < 0).mean())
    assert public["frames"] == len(labels) and public["error_rate"] == pytest.approx((public["error_rate_right"] + public["error_rate_left"]) / 2)
    assert (table["binary_mse"] == 4 * table["error_rate"]).all()
    assert table.loc["operator, full state", "error_rate"] <= public["error_rate"] < forward["error_rate"]
    breakdown = breakdown_table(predictions, loaded).set_index("frames")
    assert list(breakdown.index) == list(FRAME_KINDS) and breakdown["share_of_frames"].sum() == pytest.approx(1)
    assert breakdown["always forward share"].sum() == pytest.approx(1) and breakdown.loc["forward held", "always forward error_rate"] == 0
    old = [dataclasses.replace(s, operator_p_full=None, operator_p_public=None, operator_pose=None) for s in made]
    assert load_dataset(write_dataset(old, tmp_path / "old"))[0].operator_p_public is None  # older datasets still load
    with pytest.raises(SnnmapError, match="no operator arrays.*regenerate"):
        operator_predictions(list(load_dataset(tmp_path / "old")))


def test_frame_kinds_tell_held_keys_from_changes():
    commands = np.array([FORWARD, FORWARD, LEFT, LEFT, RIGHT, FORWARD, REVERSE, REVERSE])
    assert [FRAME_KINDS[k] for k in frame_kinds(commands)] == ["key changed or reverse", "forward held", "key changed or reverse",
                                                                "turn or pause held"] + ["key changed or reverse"] * 4


def test_score_counts_signs_per_channel_and_expectation_maps_commands():
    assert expectation(np.eye(4)).tolist() == [list(c) for c in COMMANDS]
    assert expectation([[0.5, 0.5, 0, 0]]).tolist() == [[1.0, 0.0]]
    s = score("x", [np.array([[0.5, 0.0], [1.0, -1.0]])], [np.array([[1, 1], [-1, -1]])])
    assert (s.error_rate_right, s.error_rate_left, s.frames) == (0.5, 0.5, 2) and s.mse == pytest.approx((0.25 + 1 + 4 + 0) / 4)
    assert FORWARD == COMMANDS[0]


def test_data_generate_takes_operator_settings(tmp_path, capsys):
    from snnmap.cli import main

    out = tmp_path / "data"
    assert main(["data", "generate", "-o", str(out), "--sequences", "1", "--operator", "pause_prob=0", "--operator", "stop_tolerance=0.1,0.12"]) == 0
    assert "operator pause_prob=0 stop_tolerance=0.1,0.12" in capsys.readouterr().out
    habits = load_dataset(out).generator["settings"]["operator"]["habits"]
    assert habits["pause_prob"] == 0.0 and habits["stop_tolerance"] == [0.1, 0.12]
    assert main(["data", "generate", "-o", str(tmp_path / "bad"), "--operator", "pause_prob"]) != 0
    assert "--operator takes FIELD=VALUE" in capsys.readouterr().err
    assert OperatorSettings().parse(["reaction_frames=1,3", "reaction_weights=0.5,0.5"]).reaction_frames == (1, 3)
