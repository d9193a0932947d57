"""Geometry helpers, LIDAR frame conventions and the spike-image mapping."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snnmap.data.arena import Arena
from snnmap.data.geometry import point_segment_distance, ray_cast, segment_distance, wrap_angle
from snnmap.data.lidar import LidarSpec, scan_frames
from snnmap.data.spikes import SpikeGrid, polar_to_sensor, spike_frames
from snnmap.errors import SnnmapError
from conftest import examples

GRID = SpikeGrid()
EXACT = LidarSpec(accuracy=((1e9, 0.0),), accuracy_far=0.0, dropout=0.0)


def test_ray_cast_and_distances():
    walls = np.array([[1.0, -1.0, 1.0, 1.0], [3.0, -1.0, 3.0, 1.0]])
    rng, cos_inc = ray_cast(np.zeros((3, 2)), np.array([0.0, math.pi, math.atan2(0.5, 1.0)]), walls)
    assert rng[0] == pytest.approx(1.0) and cos_inc[0] == pytest.approx(1.0)
    assert np.isinf(rng[1]) and cos_inc[1] == 0.0
    assert rng[2] == pytest.approx(math.hypot(1.0, 0.5)) and cos_inc[2] == pytest.approx(1 / math.hypot(1.0, 0.5))
    assert point_segment_distance(np.array([0.0, 2.0]), walls[0]) == pytest.approx(math.hypot(1.0, 1.0))
    assert segment_distance(np.array([0.0, 0.0, 2.0, 0.0]), walls[0]) == 0.0
    assert segment_distance(np.array([0.0, 0.0, 0.5, 0.0]), walls[0]) == pytest.approx(0.5)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi) and wrap_angle(-math.pi) == pytest.approx(math.pi)


def _still_scan(arena: Arena, pose, spec=EXACT, seed=0):
    times = np.array([0.0, 1.0])
    poses = np.array([pose, pose], dtype=float)
    return scan_frames(spec, arena.segments(), times, poses, np.array([1.0]), np.random.default_rng(seed))


def test_known_walls_land_in_expected_cells():
    # rover at (2, 5) facing +y: a wall 1 m ahead and one 0.5 m to its right (world +x);
    # room walls 2 m to either side, 5 m ahead and behind (outside the +-3 m grid)
    arena = Arena("test", ((1.0, 6.0, 3.0, 6.0), (2.5, 4.5, 2.5, 5.5)), width=4.0, length=10.0)
    scans = _still_scan(arena, (2.0, 5.0, math.pi / 2))
    a, d = scans.angles[0], scans.distances[0]
    assert d[np.argmin(np.abs(a))] == pytest.approx(1000.0, abs=0.3)  # 0 deg = heading
    assert d[np.argmin(np.abs(a - 90.0))] == pytest.approx(500.0, abs=1.0)  # 90 deg clockwise = right
    image = spike_frames(scans.angles, scans.distances, GRID)[0]
    ahead_row = math.floor((GRID.extent - 1.0) / GRID.cell)  # 19
    right_col = math.floor((0.5 + GRID.extent) / GRID.cell)  # 34
    centre = GRID.size // 2
    assert (ahead_row, right_col, centre) == (19, 34, 29)
    assert image[ahead_row, centre] == 1 and image[centre, right_col] == 1
    assert image[centre, centre] == 0 and image[2 * centre - ahead_row, centre] == 0  # nothing behind
    rows, cols = np.nonzero(image)
    x, y = GRID.cell_center(rows, cols)
    # every spike is on the forward wall (x = 1 m) or the right wall (y = 0.5 m), or a room wall
    on_known = (np.abs(x - 1.0) <= GRID.cell) | (np.abs(y - 0.5) <= GRID.cell)
    room = np.abs(np.abs(y) - 2.0) <= GRID.cell  # the room's side walls
    assert (on_known | room).all()


@settings(max_examples=examples(200), deadline=None)
@given(
    row=st.integers(0, 58),
    col=st.integers(0, 58),
    fx=st.floats(-0.45, 0.45),
    fy=st.floats(-0.45, 0.45),
    size=st.sampled_from([59, 31]),
    extent=st.sampled_from([3.0, 2.0]),
)
def test_random_points_map_to_their_cell(row, col, fx, fy, size, extent):
    grid = SpikeGrid(size, extent)
    row, col = row % size, col % size
    cx, cy = grid.cell_center(row, col)
    x, y = cx + fx * grid.cell, cy + fy * grid.cell
    r = math.hypot(x, y)
    if r < 1e-6:
        return
    angle = math.degrees(math.atan2(y, x)) % 360.0
    px, py = polar_to_sensor(np.array([angle]), np.array([r * 1000.0]))
    assert px[0] == pytest.approx(x, abs=1e-9) and py[0] == pytest.approx(y, abs=1e-9)
    image = spike_frames(np.array([[angle, 10.0]]), np.array([[r * 1000.0, 0.0]]), grid)[0]
    assert image.sum() == 1 and image[row, col] == 1


def test_spike_frames_shapes_and_padding():
    angles = np.zeros((2, 3, 4), dtype=np.float32)
    dist = np.zeros((2, 3, 4), dtype=np.float32)
    dist[1, 2, 0] = 500.0
    out = spike_frames(angles, dist, GRID)
    assert out.shape == (2, 3, 59, 59) and out.dtype == np.uint8 and out.sum() == 1
    far = spike_frames(np.array([[0.0]]), np.array([[3100.0]]), GRID)  # beyond +-3 m
    assert far.sum() == 0
    with pytest.raises(SnnmapError, match="spike grid"):
        SpikeGrid(0, 3.0)
