"""Placement: serpentine start, swap local search, capacities, multi-chip layout, errors, determinism."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snnmap.compilers.placement import Placement, place
from snnmap.errors import SnnmapError
from snnmap.hw_models import load_target
from snnmap.hw_models.target import Chip
from conftest import examples

GENERIC = load_target("generic-core").chip


def chain(n: int, order: np.ndarray | None = None) -> np.ndarray:
    """Traffic of a chain order[0] -> order[1] -> ... (identity order by default)."""
    order = np.arange(n) if order is None else order
    t = np.zeros((n, n))
    t[order[:-1], order[1:]] = 1.0
    return t


def brute_cost(pl: Placement, traffic: np.ndarray, ew: float = 1.0, ns: float = 1.0) -> float:
    n = pl.n_cores
    total = 0.0
    for i in range(n):
        for j in range(n):
            total += traffic[i, j] * (
                ew * abs(int(pl.global_col[i]) - int(pl.global_col[j])) + ns * abs(int(pl.tile_row[i]) - int(pl.tile_row[j]))
            )
    return total


def check_capacity(pl: Placement, chip: Chip) -> None:
    keys = list(zip(pl.chip.tolist(), pl.tile_row.tolist(), pl.tile_col.tolist(), pl.slot.tolist()))
    assert len(set(keys)) == pl.n_cores, "two cores in one physical slot"
    assert np.all(pl.slot >= 0) and np.all(pl.slot < chip.cores_per_tile)
    assert np.all(pl.tile_row >= 0) and np.all(pl.tile_row < chip.mesh_rows)
    assert np.all(pl.tile_col >= 0) and np.all(pl.tile_col < chip.mesh_cols)
    assert np.array_equal(pl.global_col, pl.chip * chip.mesh_cols + pl.tile_col)
    assert np.all(np.bincount(pl.chip) <= chip.cores_per_chip)
    _, per_tile = np.unique(np.stack([pl.chip, pl.tile_row, pl.tile_col]), axis=1, return_counts=True)
    assert per_tile.max() <= chip.cores_per_tile


def test_serpentine_start_puts_consecutive_cores_in_adjacent_tiles() -> None:
    n = 4 * GENERIC.cores_per_chip  # 4 chips, crossing chip borders
    pl = place(np.zeros((n, n)), GENERIC, iterations=0)
    ew, ns = pl.hops(np.arange(n - 1), np.arange(1, n))
    assert np.all(ew + ns <= 1)
    # cores_per_tile consecutive cores share a tile, then the next tile is one hop away
    same = (ew + ns) == 0
    assert same.sum() == n - n // GENERIC.cores_per_tile
    assert np.array_equal(pl.chip, np.arange(n) // GENERIC.cores_per_chip)  # a chip is filled before the next
    check_capacity(pl, GENERIC)


def test_serpentine_on_odd_mesh_and_partial_tiles() -> None:
    chip = Chip(cores_per_chip=14, cores_per_tile=3, mesh_rows=3, mesh_cols=3, max_chips=3)
    n = 40
    pl = place(np.zeros((n, n)), chip, iterations=0)
    ew, ns = pl.hops(np.arange(n - 1), np.arange(1, n))
    within = pl.chip[:-1] == pl.chip[1:]
    assert np.all((ew + ns)[within] <= 1)
    check_capacity(pl, chip)
    assert pl.n_chips == 3 and pl.global_cols == 9


def test_shuffled_chain_is_laid_out_in_order() -> None:
    """A chain of 128 cores in random order: the ordered start and the search find the fewest hops, one per tile boundary."""
    rng = np.random.default_rng(3)
    n = 128
    t = chain(n, rng.permutation(n))
    pl = place(t, GENERIC, seed=0)
    assert pl.cost_after == n // GENERIC.cores_per_tile - 1
    assert pl.cost_after == pytest.approx(brute_cost(pl, t))
    start = place(t, GENERIC, iterations=0)
    assert start.cost_before == start.cost_after == pytest.approx(brute_cost(start, t))
    assert pl.cost_before == start.cost_before
    check_capacity(pl, GENERIC)


def test_search_improves_on_the_ordered_start_and_never_increases_cost() -> None:
    rng = np.random.default_rng(4)
    n = 300  # a shuffled chain plus 0.2 % random links, over 3 chips
    t = chain(n, rng.permutation(n)) + rng.random((n, n)) * (rng.random((n, n)) < 0.002)
    pl = place(t, GENERIC, seed=0)
    assert pl.swaps > 0 and pl.passes > 1
    assert pl.cost_after < 0.5 * pl.cost_before
    assert pl.cost_after == pytest.approx(brute_cost(pl, t))
    check_capacity(pl, GENERIC)


def test_sparse_and_dense_traffic_give_the_same_placement() -> None:
    from scipy import sparse

    rng = np.random.default_rng(6)
    n = 200
    t = rng.random((n, n)) * (rng.random((n, n)) < 0.03)
    a, b = place(t, GENERIC, seed=2), place(sparse.csr_array(t), GENERIC, seed=2)
    assert np.array_equal(a.global_col, b.global_col) and np.array_equal(a.tile_row, b.tile_row) and np.array_equal(a.slot, b.slot)
    assert a.cost_after == b.cost_after and b.cost_of(sparse.coo_array(t)) == pytest.approx(a.cost_of(t))


def test_hop_costs_weight_the_axes() -> None:
    rng = np.random.default_rng(5)
    n = 64
    t = rng.random((n, n)) * (rng.random((n, n)) < 0.1)
    pl = place(t, GENERIC, hop_costs=(3.0, 0.5))
    assert pl.hop_costs == (3.0, 0.5)
    assert pl.cost_after == pytest.approx(brute_cost(pl, t, 3.0, 0.5))
    assert pl.cost_after <= pl.cost_before
    assert pl.cost_of(t) == pytest.approx(pl.cost_after)


@settings(max_examples=examples(40), deadline=None)
@given(
    rows=st.integers(1, 3),
    cols=st.integers(1, 3),
    cpt=st.integers(1, 3),
    chips=st.integers(1, 3),
    fill=st.floats(0.3, 1.0),
    seed=st.integers(0, 2**16),
    density=st.floats(0.05, 0.6),
)
def test_result_is_a_neighbourhood_swap_optimum_and_respects_capacity(rows, cols, cpt, chips, fill, seed, density) -> None:
    """Brute force: no swap of a core with the content of any slot in its neighbourhood lowers the cost.

    A core's neighbourhood: the tiles equal or next to (one mesh hop, or one step in fill order)
    its own tile or the tile of any core it exchanges packets with, its own tile excluded.
    """
    cpc = max(1, int(rows * cols * cpt * fill))
    chip = Chip(cores_per_chip=cpc, cores_per_tile=cpt, mesh_rows=rows, mesh_cols=cols, max_chips=chips)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, cpc * chips + 1))
    t = rng.random((n, n)) * (rng.random((n, n)) < density)
    pl = place(t, chip, seed=seed)
    check_capacity(pl, chip)
    assert pl.cost_after <= pl.cost_before + 1e-9
    assert pl.cost_after == pytest.approx(brute_cost(pl, t), abs=1e-9)

    # every physical slot of the used chips in fill order, as (row, global col, chip, slot)
    start = place(np.zeros((chips * cpc, chips * cpc)), chip, iterations=0)  # fills every slot
    all_slots = [s for s in zip(start.tile_row.tolist(), start.global_col.tolist(), start.chip.tolist(), start.slot.tolist()) if s[2] < pl.n_chips]
    tiles = list(dict.fromkeys((r, c) for r, c, _, _ in all_slots))  # in fill order
    where = {s: i for i, s in enumerate(zip(pl.tile_row.tolist(), pl.global_col.tolist(), pl.chip.tolist(), pl.slot.tolist()))}
    row, col = pl.tile_row.astype(float), pl.global_col.astype(float)
    talks = (t + t.T) > 0

    def cost(r: np.ndarray, c: np.ndarray) -> float:
        return float(np.sum(t * (np.abs(c[:, None] - c[None, :]) + np.abs(r[:, None] - r[None, :]))))

    def neighbourhood(a: int) -> set[tuple[int, int]]:
        centres = {(int(row[k]), int(col[k])) for k in range(n) if k == a or talks[a, k]}
        near = set(centres)
        for r, c in centres:
            near |= {(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))}
            i = tiles.index((r, c))
            near |= set(tiles[max(i - 1, 0) : i + 2])
        return near - {(int(row[a]), int(col[a]))}

    base = cost(row, col)
    for a in range(n):
        for s in all_slots:
            if s[:2] not in neighbourhood(a):
                continue
            b = where.get(s)
            r, c = row.copy(), col.copy()
            r[a], c[a] = s[0], s[1]
            if b is not None:
                r[b], c[b] = row[a], col[a]
            assert cost(r, c) >= base - 1e-9 * max(base, 1.0)


def test_core_moves_into_an_empty_slot() -> None:
    """Cores 0, 1 fill tile 0 and core 2 sits alone in tile 1; only moving core 1 into tile 1's free slot helps."""
    chip = Chip(cores_per_chip=4, cores_per_tile=2, mesh_rows=1, mesh_cols=2, max_chips=1)
    t = np.zeros((3, 3))
    t[1, 2] = t[2, 1] = 1.0
    pl = place(t, chip)
    assert pl.cost_before == 2.0 and pl.cost_after == 0.0
    assert pl.global_col[1] == pl.global_col[2] != pl.global_col[0]


def test_cores_move_across_chips() -> None:
    """Two chips of one tile each: the talking pair split across the chip border is brought together."""
    chip = Chip(cores_per_chip=2, cores_per_tile=2, mesh_rows=1, mesh_cols=1, max_chips=2)
    t = np.zeros((4, 4))
    t[1, 2] = t[2, 1] = t[0, 3] = 1.0
    pl = place(t, chip)
    assert pl.cost_before == 3.0 and pl.cost_after == 0.0
    assert pl.chip[1] == pl.chip[2] != pl.chip[0] == pl.chip[3]


def test_multi_chip_layout() -> None:
    n = 300  # 3 chips of 128
    rng = np.random.default_rng(0)
    t = chain(n) + 0.1 * rng.random((n, n)) * (rng.random((n, n)) < 0.01)
    pl = place(t, GENERIC, seed=1)
    assert pl.n_chips == 3
    assert pl.global_cols == 3 * GENERIC.mesh_cols and pl.global_rows == GENERIC.mesh_rows
    assert set(pl.chip.tolist()) <= {0, 1, 2}
    check_capacity(pl, GENERIC)
    start = place(t, GENERIC, iterations=0)
    assert np.bincount(start.chip).tolist() == [128, 128, 44]


def test_too_many_cores_is_a_one_line_error() -> None:
    chip = Chip(cores_per_chip=8, cores_per_tile=2, mesh_rows=2, mesh_cols=2, max_chips=2)
    with pytest.raises(SnnmapError) as err:
        place(np.zeros((17, 17)), chip)
    msg = str(err.value)
    assert "\n" not in msg
    assert "17 cores" in msg and "16" in msg and "max_chips" in msg
    place(np.zeros((16, 16)), chip)  # exactly full is fine


@pytest.mark.parametrize(
    "traffic, kw, needle",
    [
        (np.zeros((3, 4)), {}, "square"),
        (-np.ones((3, 3)), {}, "negative"),
        (np.full((3, 3), np.nan), {}, "NaN"),
        (np.zeros((0, 0)), {}, "no cores"),
        (np.zeros((3, 3)), {"hop_costs": (1.0, -1.0)}, "hop_costs"),
        (np.zeros((3, 3)), {"iterations": -1}, "iterations"),
        (np.zeros((3, 3)), {"seed": -1}, "seed"),
    ],
)
def test_bad_inputs(traffic, kw, needle) -> None:
    with pytest.raises(SnnmapError, match=needle):
        place(traffic, GENERIC, **kw)


def test_deterministic_for_a_seed() -> None:
    rng = np.random.default_rng(11)
    n = 200
    t = rng.random((n, n)) * (rng.random((n, n)) < 0.05)
    a, b = place(t, GENERIC, seed=7), place(t, GENERIC, seed=7)
    for f in ("chip", "tile_row", "tile_col", "global_col", "slot"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert a.cost_after == b.cost_after and a.swaps == b.swaps


def test_iterations_limits_passes() -> None:
    rng = np.random.default_rng(4)
    n = 300
    t = chain(n, rng.permutation(n)) + rng.random((n, n)) * (rng.random((n, n)) < 0.002)
    one = place(t, GENERIC, iterations=1)
    full = place(t, GENERIC)
    assert one.passes == 1 and full.passes > 1
    assert full.cost_after <= one.cost_after < one.cost_before


def test_hop_matrices_and_same_tile() -> None:
    n = 20
    pl = place(chain(n), GENERIC, iterations=0)
    assert pl.hops_ew.shape == (n, n) and pl.hops_ew.dtype == np.int32
    ew, ns = pl.hops(3, 17)
    assert pl.hops_ew[3, 17] == ew and pl.hops_ns[3, 17] == ns
    assert np.array_equal(pl.hops_ew, pl.hops_ew.T) and np.all(np.diag(pl.hops_ew) == 0)
    # cores 0..3 share tile 0: zero hops, and traffic among them costs nothing
    assert np.all(pl.hops_ew[:4, :4] == 0) and np.all(pl.hops_ns[:4, :4] == 0)
    t = np.zeros((n, n))
    t[:4, :4] = 5.0
    assert place(t, GENERIC).cost_after == 0.0
    with pytest.raises(ValueError):
        pl.chip[0] = 1  # arrays are read-only
