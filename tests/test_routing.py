"""XY routing: link loads against a path-walking reference, hop totals, same-tile traffic, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snnmap.compilers.placement import place
from snnmap.compilers.routing import path_hops, route
from snnmap.errors import SnnmapError
from snnmap.hw_models import load_target
from snnmap.hw_models.target import Chip
from conftest import examples

GENERIC = load_target("generic-core").chip


def reference_route(pl, packets):
    """Walk every path hop by hop: east-west along the source row, then north-south along the destination column."""
    rows, cols = pl.global_rows, pl.global_cols
    ew_links = np.zeros((rows, cols - 1, 2))
    ns_links = np.zeros((rows - 1, cols, 2))
    per_src = np.zeros(pl.n_cores)
    for i in range(pl.n_cores):
        for j in range(pl.n_cores):
            p = packets[i, j]
            if p == 0:
                continue
            r, c = int(pl.tile_row[i]), int(pl.global_col[i])
            r2, c2 = int(pl.tile_row[j]), int(pl.global_col[j])
            while c != c2:
                if c2 > c:
                    ew_links[r, c, 0] += p
                    c += 1
                else:
                    ew_links[r, c - 1, 1] += p
                    c -= 1
                per_src[i] += p
            while r != r2:
                if r2 > r:
                    ns_links[r, c, 0] += p
                    r += 1
                else:
                    ns_links[r - 1, c, 1] += p
                    r -= 1
                per_src[i] += p
    return ew_links, ns_links, per_src


@settings(max_examples=examples(60), deadline=None)
@given(
    rows=st.integers(1, 4),
    cols=st.integers(1, 4),
    cpt=st.integers(1, 3),
    chips=st.integers(1, 3),
    seed=st.integers(0, 2**16),
    density=st.floats(0.0, 1.0),
    integer=st.booleans(),
    iterations=st.sampled_from([0, 1, None]),
)
def test_link_loads_match_path_walking_reference(rows, cols, cpt, chips, seed, density, integer, iterations) -> None:
    chip = Chip(cores_per_chip=rows * cols * cpt, cores_per_tile=cpt, mesh_rows=rows, mesh_cols=cols, max_chips=chips)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, chip.max_cores + 1))
    mask = rng.random((n, n)) < density
    packets = (rng.integers(0, 5, (n, n)) if integer else rng.random((n, n))) * mask
    pl = place(packets.astype(float), chip, seed=seed, iterations=iterations)
    got = route(pl, chip, packets)
    ew_ref, ns_ref, per_src = reference_route(pl, packets)

    assert got.links_ew.shape == (pl.global_rows, pl.global_cols - 1, 2)
    assert got.links_ns.shape == (pl.global_rows - 1, pl.global_cols, 2)
    np.testing.assert_allclose(got.links_ew, ew_ref, atol=1e-9)
    np.testing.assert_allclose(got.links_ns, ns_ref, atol=1e-9)
    np.testing.assert_allclose(got.source_hops, per_src, atol=1e-9)
    if integer:
        assert got.links_ew.dtype == np.int64 and isinstance(got.total_hops, int)

    # total hops = sum of per-link loads = sum packets * hop matrices
    hew, hns = path_hops(pl)
    assert got.total_hops_ew == pytest.approx(got.links_ew.sum(), abs=1e-9)
    assert got.total_hops_ns == pytest.approx(got.links_ns.sum(), abs=1e-9)
    assert got.total_hops_ew == pytest.approx(float(np.sum(packets * hew)), abs=1e-9)
    assert got.total_hops_ns == pytest.approx(float(np.sum(packets * hns)), abs=1e-9)
    assert got.source_hops_ew.sum() == pytest.approx(got.total_hops_ew, abs=1e-9)
    assert got.total_hops_ew + got.total_hops_ns == pytest.approx(pl.cost_of(packets.astype(float), (1, 1)), abs=1e-9)
    all_loads = np.concatenate([got.links_ew.ravel(), got.links_ns.ravel(), [0]])
    assert got.max_link_load == pytest.approx(all_loads.max())


def test_same_tile_traffic_costs_no_hops() -> None:
    n = 8
    pl = place(np.zeros((n, n)), GENERIC, iterations=0)
    packets = np.zeros((n, n), dtype=np.int64)
    packets[:4, :4] = 7  # cores 0..3 share tile 0
    r = route(pl, GENERIC, packets)
    assert r.total_hops == 0 and r.max_link_load == 0
    assert not r.links_ew.any() and not r.links_ns.any()


def test_single_route_and_directions() -> None:
    chip = Chip(cores_per_chip=4, cores_per_tile=1, mesh_rows=2, mesh_cols=2, max_chips=2)
    pl = place(np.zeros((8, 8)), chip, iterations=0)
    # serpentine: col 0 down (cores 0,1), col 1 up (2,3), col 2 down (4,5), col 3 up (6,7)
    assert pl.global_col.tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
    assert pl.tile_row.tolist() == [0, 1, 1, 0, 0, 1, 1, 0]
    packets = np.zeros((8, 8))
    packets[0, 7] = 2.0  # row 0, col 0 -> row 0, col 3: three hops east
    packets[5, 1] = 1.0  # row 1, col 2 -> row 1, col 0: two hops west
    packets[7, 5] = 3.0  # row 0, col 3 -> row 1, col 2: one west in row 0, then one south in col 2
    r = route(pl, chip, packets)
    assert r.links_ew[0, :, 0].tolist() == [2, 2, 2]
    assert r.links_ew[1, :, 1].tolist() == [1, 1, 0]
    assert r.links_ew[0, 2, 1] == 3 and r.links_ns[0, 2, 0] == 3
    assert r.total_hops_ew == 6 + 2 + 3 and r.total_hops_ns == 3
    assert r.max_link_load == 3
    assert r.source_hops.tolist() == [6, 0, 0, 0, 0, 2, 0, 6]


def test_route_errors() -> None:
    pl = place(np.zeros((5, 5)), GENERIC)
    with pytest.raises(SnnmapError, match="shape"):
        route(pl, GENERIC, np.zeros((4, 4)))
    with pytest.raises(SnnmapError, match="negative"):
        route(pl, GENERIC, -np.ones((5, 5)))
    other = Chip(cores_per_chip=8, cores_per_tile=2, mesh_rows=2, mesh_cols=2, max_chips=1)
    with pytest.raises(SnnmapError, match="chip"):
        route(pl, other, np.zeros((5, 5)))
