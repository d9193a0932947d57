"""Placement: put the partitioner's logical cores on the physical cores of a global tile mesh.

Global mesh. `k` chips (k = ceil(n / cores_per_chip)) sit side by side along the east-west
axis: chip c covers global tile columns c*mesh_cols .. (c+1)*mesh_cols - 1, all chips share
rows 0 .. mesh_rows - 1 (row 0 is north). Tiles are ordered by a column-major serpentine
over the global columns: global column g is walked north to south when g is even and south
to north when g is odd, so consecutive tiles in that order are always one hop apart. A chip's
physical cores sit, cores_per_tile per tile, in the first `Chip.tiles_per_chip` tiles of its
columns in that order (the last one partly filled when cores_per_tile does not divide
cores_per_chip); the remaining tile positions of a larger mesh are routers only. These
k * cores_per_chip physical cores are the slots of the placement, so any assignment of
logical cores to distinct slots respects both the per-tile and the per-chip capacity.

Objective. With hop costs (ew, ns) the cost of a placement is

    cost = sum_ij traffic[i, j] * (ew * |gcol_i - gcol_j| + ns * |row_i - row_j|),

zero for cores in the same tile, i.e. the weighted Manhattan length of dimension-order routes.

Algorithm (time and memory linear in the traffic's non-zeros and in the cores times the mesh's
rows plus columns, which a target bounds by max_chips). With W =
traffic + traffic^T (zero diagonal, sparse), D[u, v] the hop cost between tiles u and v, t_a
the tile of core a and C[a, u] = sum_k W[a, k] D[u, t_k] the cost core a would pay in tile u,
swapping a with the content x of a slot in tile u changes the cost by

    delta = C[a, u] - C[a, t_a] + C[x, t_a] - C[x, u] + 2 W[a, x] D[t_a, u]

(only the first two terms when the slot is empty).

1. Start: the serpentine fill in reverse Cuthill-McKee order of W (scipy.sparse.csgraph), a
   bandwidth-reducing order in which cores that exchange packets sit close, so the fill puts
   them in the same or nearby tiles; the fill in core order instead where that is cheaper.
2. Search: a seeded, deterministic best-improvement swap search over each core's
   neighbourhood: every slot of the tiles equal or next to (one mesh hop, or one step in fill
   order) its own tile or the tile of a core it exchanges packets with. Each pass visits the
   cores in a seeded random order in blocks; a block proposes, for each core, its best swap
   from the state at the block's start (C from per-core tables over columns and rows, see
   :class:`_PartnerSums`),
   and applies those that, recomputed exactly from the current state, still lower the cost by
   more than a relative 1e-10. A pass that applies no swap ends the search (no swap within any
   core's neighbourhood improves: a neighbourhood-swap local optimum), as does reaching
   `iterations` passes.

The neighbourhood replaces an exhaustive search over all cores x slots (quadratic per pass):
a core's own cost is least at a weighted median of its partners' positions, so the moves
that matter lie near its partners, and the ordered start brings partners near each other.
On the generated 1,296-core network this finds a placement with about half the hops of the
exhaustive search from the plain fill, in a fraction of its time.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import reverse_cuthill_mckee

from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Chip

__all__ = ["Placement", "place", "placement_cost"]

# A pass visits the cores in this many blocks; each block's proposals use the state at its start.
_BLOCKS_PER_PASS = 4
# A swap is applied only if it lowers the cost by more than this fraction of the current cost,
# far above the rounding error of the tables that propose it.
_REL_TOL = 1e-10
# A core's neighbourhood: the tiles within one hop (Manhattan) of its own and its partners' tiles.
_STEPS = np.array([(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)])


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Placement:
    """Where each logical core sits. Per-core int64 arrays, indexed by logical core 0..n-1:

    chip (0..n_chips-1), tile_row (0..mesh_rows-1), tile_col (column within its chip,
    0..mesh_cols-1), global_col = chip * mesh_cols + tile_col, slot (physical core within its
    tile, 0..cores_per_tile-1). cost_before / cost_after: the objective of the serpentine fill in
    core order (or of the given slots) and of the returned placement under `hop_costs` = (east-west, north-south) cost per hop.
    passes: local-search passes run; swaps: swaps applied.
    """

    chip: np.ndarray
    tile_row: np.ndarray
    tile_col: np.ndarray
    global_col: np.ndarray
    slot: np.ndarray
    cost_before: float
    cost_after: float
    hop_costs: tuple[float, float]
    n_chips: int
    mesh_rows: int
    mesh_cols: int
    cores_per_tile: int
    passes: int
    swaps: int

    @property
    def n_cores(self) -> int:
        return int(self.chip.shape[0])

    @property
    def global_rows(self) -> int:
        return self.mesh_rows

    @property
    def global_cols(self) -> int:
        return self.n_chips * self.mesh_cols

    def hops(self, i: np.ndarray | int, j: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """(east-west, north-south) hops of a dimension-order route from core i to core j.

        |global_col_i - global_col_j| and |tile_row_i - tile_row_j|, broadcast over array
        arguments; 0 and 0 for cores in the same tile. The one place hop counts are computed.
        """
        i, j = np.asarray(i), np.asarray(j)
        ew = np.abs(self.global_col[i] - self.global_col[j])
        ns = np.abs(self.tile_row[i] - self.tile_row[j])
        return ew, ns

    @functools.cached_property
    def _hop_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        idx = np.arange(self.n_cores)
        ew, ns = self.hops(idx[:, None], idx[None, :])
        return _readonly(ew.astype(np.int32)), _readonly(ns.astype(np.int32))

    @property
    def hops_ew(self) -> np.ndarray:
        """n x n int32 east-west hop counts, computed on first use and cached."""
        return self._hop_matrices[0]

    @property
    def hops_ns(self) -> np.ndarray:
        """n x n int32 north-south hop counts, computed on first use and cached."""
        return self._hop_matrices[1]

    def cost_of(self, traffic: np.ndarray, hop_costs: tuple[float, float] | None = None) -> float:
        """sum_ij traffic[i, j] * (ew * hops_ew[i, j] + ns * hops_ns[i, j]) for this placement."""
        ew, ns = self.hop_costs if hop_costs is None else _check_hop_costs(hop_costs)
        return placement_cost(_check_traffic(traffic, self.n_cores), self.global_col, self.tile_row, ew, ns)


def placement_cost(traffic, global_col: np.ndarray, row: np.ndarray, ew: float, ns: float) -> float:
    """sum_ij traffic[i, j] * (ew * |col_i - col_j| + ns * |row_i - row_j|), over the non-zeros of a dense or sparse matrix."""
    t = sparse.coo_array(traffic)
    gc, r = np.asarray(global_col, np.float64), np.asarray(row, np.float64)
    return float(t.data @ (ew * np.abs(gc[t.row] - gc[t.col]) + ns * np.abs(r[t.row] - r[t.col])))


def _check_traffic(traffic, n: int | None = None) -> sparse.csr_array:
    """The traffic as a float64 CSR array, or a one-line SnnmapError naming what is wrong."""
    t = traffic if sparse.issparse(traffic) else np.asarray(traffic)
    if t.ndim != 2 or t.shape[0] != t.shape[1]:
        raise SnnmapError(f"traffic has shape {t.shape}; pass a square n x n matrix of packets per timestep")
    if n is not None and t.shape[0] != n:
        raise SnnmapError(f"traffic is {t.shape[0]} x {t.shape[0]} but the placement has {n} cores; pass an {n} x {n} matrix")
    if not (np.issubdtype(t.dtype, np.number) or t.dtype == np.bool_) or np.issubdtype(t.dtype, np.complexfloating):
        raise SnnmapError(f"traffic has dtype {t.dtype}; pass a real-valued matrix")
    t = sparse.csr_array(t, dtype=np.float64)
    t.sum_duplicates()
    t.eliminate_zeros()
    if not np.all(np.isfinite(t.data)):
        raise SnnmapError("traffic contains NaN or infinite values; pass finite packet rates")
    if t.nnz and t.data.min() < 0:
        raise SnnmapError(f"traffic contains a negative rate ({t.data.min()}); packet rates must be >= 0")
    return t


def _check_hop_costs(hop_costs: tuple[float, float]) -> tuple[float, float]:
    try:
        ew, ns = (float(c) for c in hop_costs)
    except (TypeError, ValueError):
        raise SnnmapError(f"hop_costs = {hop_costs!r}; pass two numbers (east-west, north-south)") from None
    if not (math.isfinite(ew) and math.isfinite(ns) and ew >= 0 and ns >= 0):
        raise SnnmapError(f"hop_costs = {hop_costs!r}; both costs must be finite and >= 0")
    return ew, ns


def _slot_geometry(chip: Chip, n_chips: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every physical slot s = chip * cores_per_chip + local core: (row, global column, slot in tile).

    Local core l of a chip is in its serpentine tile q = l // cores_per_tile, at position l % cores_per_tile.
    """
    cpc, cpt, rows, cols = chip.cores_per_chip, chip.cores_per_tile, chip.mesh_rows, chip.mesh_cols
    s = np.arange(n_chips * cpc)
    k, local = np.divmod(s, cpc)
    q, in_tile = np.divmod(local, cpt)
    lcol, pos = np.divmod(q, rows)
    gcol = k * cols + lcol
    row = np.where(gcol % 2 == 0, pos, rows - 1 - pos)
    return row, gcol, in_tile


def place(
    traffic: np.ndarray,
    chip: Chip,
    *,
    seed: int = 0,
    iterations: int | None = None,
    hop_costs: tuple[float, float] = (1.0, 1.0),
    slots: np.ndarray | None = None,
) -> Placement:
    """Place n logical cores (traffic is n x n packets per timestep, i -> j) on ceil(n / cores_per_chip) chips.

    Ordered serpentine start, then at most `iterations` local-search passes (None: until a pass
    finds no improving swap; 0: the serpentine fill in core order). Deterministic for a given seed. ``slots``
    (physical slot per logical core, chip * cores_per_chip + core) fixes the placement where
    the partition already chose the physical cores (whole-layer mapping); no search then.
    Raises SnnmapError when n exceeds cores_per_chip * max_chips or the inputs are malformed.
    """
    t = _check_traffic(traffic)
    ew, ns = _check_hop_costs(hop_costs)
    if iterations is not None and (isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 0):
        raise SnnmapError(f"iterations = {iterations!r}; pass None or an integer >= 0")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SnnmapError(f"seed = {seed!r}; pass an integer >= 0")
    n = t.shape[0]
    if n == 0:
        raise SnnmapError("traffic is 0 x 0: there are no cores to place; partition a non-empty network first")
    cpc = chip.cores_per_chip
    n_chips = -(-n // cpc) if slots is None else int(np.max(slots)) // cpc + 1
    if n_chips > chip.max_chips:
        raise SnnmapError(
            f"placement needs {n} cores ({n_chips} chips of {cpc}) but the target offers at most "
            f"{chip.max_cores} ({chip.max_chips} chips x {cpc} cores); partition into fewer cores "
            f"(larger per-core budgets or a smaller network) or use a target with more chips (chip.max_chips)"
        )

    row_of_slot, gcol_of_slot, in_tile_of_slot = _slot_geometry(chip, n_chips)
    n_tiles = n_chips * chip.tiles_per_chip

    slot_of_core = np.arange(n) if slots is None else np.asarray(slots, np.int64)
    cost_before = placement_cost(t, gcol_of_slot[slot_of_core], row_of_slot[slot_of_core], ew, ns)
    passes = swaps = 0
    if slots is None and iterations != 0 and cost_before > 0 and n_tiles > 1:
        w = _symmetric(t)
        ordered = _ordered_fill(w)
        if placement_cost(t, gcol_of_slot[ordered], row_of_slot[ordered], ew, ns) < cost_before:
            slot_of_core = ordered
        slot_of_core, passes, swaps = _local_search(
            w, slot_of_core, gcol_of_slot, row_of_slot, (ew, ns), n_chips * chip.mesh_cols, chip.mesh_rows,
            np.random.default_rng(seed), iterations,
        )

    sl = slot_of_core
    k = gcol_of_slot[sl] // chip.mesh_cols
    gcol = gcol_of_slot[sl]
    row = row_of_slot[sl]
    cost_after = placement_cost(t, gcol, row, ew, ns) if passes else cost_before
    if cost_after > cost_before:  # cannot happen beyond rounding; keep the contract regardless
        slot_of_core, cost_after, swaps = np.arange(n), cost_before, 0  # only reachable after a search, so slots is None
        sl = slot_of_core
        k, gcol, row = gcol_of_slot[sl] // chip.mesh_cols, gcol_of_slot[sl], row_of_slot[sl]
    return Placement(
        chip=_readonly(k.astype(np.int64)),
        tile_row=_readonly(row.astype(np.int64)),
        tile_col=_readonly((gcol - k * chip.mesh_cols).astype(np.int64)),
        global_col=_readonly(gcol.astype(np.int64)),
        slot=_readonly(in_tile_of_slot[sl].astype(np.int64)),
        cost_before=cost_before,
        cost_after=cost_after,
        hop_costs=(ew, ns),
        n_chips=n_chips,
        mesh_rows=chip.mesh_rows,
        mesh_cols=chip.mesh_cols,
        cores_per_tile=chip.cores_per_tile,
        passes=passes,
        swaps=swaps,
    )


def _symmetric(t: sparse.csr_array) -> sparse.csr_array:
    """W = traffic + traffic^T without its diagonal, padded with an empty row and column n, indices sorted."""
    w = sparse.block_diag([t + t.T, sparse.csr_array((1, 1))], format="csr")
    w.setdiag(0.0)
    w.eliminate_zeros()
    w.sort_indices()
    return sparse.csr_array(w)


def _ordered_fill(w: sparse.csr_array) -> np.ndarray:
    """Slot of each core in the serpentine fill in reverse Cuthill-McKee order of ``w`` (its last row: the empty dummy)."""
    order = reverse_cuthill_mckee(w, symmetric_mode=True)
    order = order[order < w.shape[0] - 1]
    slot = np.empty(len(order), np.int64)
    slot[order] = np.arange(len(order))
    return slot


def _ranges(starts: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """The concatenation of arange(starts[i], starts[i] + sizes[i]) over i."""
    return np.repeat(starts - np.cumsum(sizes) + sizes, sizes) + np.arange(sizes.sum())


class _PartnerSums:
    """C[y, u] = sum_k W[y, k] (ew |col_u - col_k| + ns |row_u - row_k|) as C = ew P[y, col_u] + ns Q[y, row_u].

    P[y, g] = sum_k W[y, k] |g - col_k| over the global columns g (Q likewise over rows): with A[y, c]
    the weight y sends to cores in column c and S0, S1 the prefix sums of A and of A c along the
    columns (totals T0, T1), P = g (2 S0 - T0) - 2 S1 + T1. The tables are (n+1) x (columns +
    rows): O(n) for a target, whose mesh is at most max_chips * mesh_cols columns wide.
    """

    def __init__(self, w: sparse.csr_array, owner: np.ndarray, core_col: np.ndarray, core_row: np.ndarray,
                 sizes: tuple[int, int], hop_costs: tuple[float, float]):
        self._tables = [cost * self._table(owner, coord[w.indices], w.data, w.shape[0], size)
                        for coord, size, cost in zip((core_col, core_row), sizes, hop_costs)]

    @staticmethod
    def _table(owner: np.ndarray, coord: np.ndarray, weight: np.ndarray, n: int, size: int) -> np.ndarray:
        a = np.bincount(owner * size + coord, weights=weight, minlength=n * size).reshape(n, size)
        g = np.arange(size, dtype=np.float64)
        s0, s1 = np.cumsum(a, axis=1), np.cumsum(a * g, axis=1)
        return g * (2 * s0 - s0[:, -1:]) - 2 * s1 + s1[:, -1:]

    def __call__(self, y: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        return self._tables[0][y, col] + self._tables[1][y, row]


def _local_search(
    w: sparse.csr_array,
    start: np.ndarray,
    col_of_slot: np.ndarray,
    row_of_slot: np.ndarray,
    hop_costs: tuple[float, float],
    n_cols: int,
    n_rows: int,
    rng: np.random.Generator,
    iterations: int | None,
) -> tuple[np.ndarray, int, int]:
    """Swap local search over each core's neighbourhood from slots ``start``; returns (slot of each core, passes, swaps).

    ``w`` is the (n+1) x (n+1) symmetric W with sorted indices and an empty last row: core n is
    the content of every empty slot, so empty slots need no special case. See the module docstring.
    """
    n = w.shape[0] - 1
    ew, ns = hop_costs
    n_slots = col_of_slot.shape[0]
    tile_of_slot = np.cumsum(np.r_[False, (col_of_slot[1:] != col_of_slot[:-1]) | (row_of_slot[1:] != row_of_slot[:-1])])
    grid = _TileGrid(tile_of_slot, col_of_slot, row_of_slot, n_cols, n_rows)
    item_at_slot = np.full(n_slots + 1, n)  # slot n_slots: the dummy core's, outside the mesh
    item_at_slot[start] = np.arange(n)
    slot_of_core = np.append(start, n_slots)
    col_of, row_of, tile_of = (np.append(a, 0) for a in (col_of_slot, row_of_slot, tile_of_slot))
    owner = np.repeat(np.arange(n + 1, dtype=np.int64), np.diff(w.indptr))
    entry_key = owner * (n + 1) + w.indices  # sorted: rows in order, indices sorted within rows

    def weight(a: np.ndarray, x: np.ndarray) -> np.ndarray:
        """W[a, x] by binary search over the entries."""
        key = a * (n + 1) + x
        at = np.minimum(np.searchsorted(entry_key, key), len(entry_key) - 1)
        return np.where(entry_key[at] == key, w.data[at], 0.0)

    def delta(c_of, a: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Cost change of swapping each core a with the content x of slot s (module docstring)."""
        x, sa = item_at_slot[s], slot_of_core[a]
        ca, ra, cs, rs = col_of[sa], row_of[sa], col_of[s], row_of[s]
        c = c_of(np.concatenate([a, a, x, x]), np.concatenate([cs, ca, ca, cs]), np.concatenate([rs, ra, ra, rs])).reshape(4, -1)
        return c[0] - c[1] + c[2] - c[3] + 2.0 * weight(a, x) * (ew * np.abs(ca - cs) + ns * np.abs(ra - rs))

    def direct(y: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        """C[y, (col, row)] summed over y's entries at the current positions."""
        size = np.diff(w.indptr)[y]
        entry = _ranges(w.indptr[y], size)
        pair = np.repeat(np.arange(len(y)), size)
        k = slot_of_core[w.indices[entry]]
        hop = ew * np.abs(col[pair] - col_of[k]) + ns * np.abs(row[pair] - row_of[k])
        return np.bincount(pair, weights=w.data[entry] * hop, minlength=len(y))

    rank = np.zeros(n, np.int64)

    def best_swaps(estimate: _PartnerSums, cores: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
        """Each core's best swap by the estimate, where it gains more than tol: (cores, slots) in the order of ``cores``."""
        a, s = grid.neighbourhood(cores, w, tile_of[slot_of_core])
        if not len(a):
            return a, s
        gain = delta(estimate, a, s)
        start = np.flatnonzero(np.r_[True, a[1:] != a[:-1]])  # the pairs come grouped by core
        least = np.repeat(np.minimum.reduceat(gain, start), np.diff(np.r_[start, len(a)]))
        best = -np.maximum.reduceat(np.where(gain == least, -np.arange(len(a)), -len(a)), start)  # first best per core
        best = best[gain[best] < -tol]
        rank[cores] = np.arange(len(cores))
        best = best[np.argsort(rank[a[best]])]
        return a[best], s[best]

    block = -(-n // _BLOCKS_PER_PASS)
    passes = swaps = 0
    while iterations is None or passes < iterations:
        passes += 1
        cost = 0.5 * float(np.sum(direct(np.arange(n), col_of[slot_of_core[:n]], row_of[slot_of_core[:n]])))
        if cost <= 0:
            break
        tol = _REL_TOL * cost
        applied = 0
        order = rng.permutation(n)
        for lo in range(0, n, block):
            estimate = _PartnerSums(w, owner, col_of[slot_of_core], row_of[slot_of_core], (n_cols, n_rows), hop_costs)
            for core, slot in zip(*best_swaps(estimate, order[lo : lo + block], tol)):
                here = slot_of_core[core]
                if tile_of[here] == tile_of[slot] or not delta(direct, np.array([core]), np.array([slot]))[0] < -tol:
                    continue  # an earlier swap of this pass moved the core or changed the gain
                other = item_at_slot[slot]
                item_at_slot[here], item_at_slot[slot] = other, core
                slot_of_core[core] = slot
                if other < n:
                    slot_of_core[other] = here
                applied += 1
        swaps += applied
        if applied == 0:
            break
    return slot_of_core[:n], passes, swaps


class _TileGrid:
    """The tiles that hold slots (numbered in fill order), and each core's neighbourhood of candidate slots."""

    def __init__(self, tile_of_slot: np.ndarray, col_of_slot: np.ndarray, row_of_slot: np.ndarray, n_cols: int, n_rows: int):
        first = np.flatnonzero(np.r_[True, tile_of_slot[1:] != tile_of_slot[:-1]])  # slots run tile by tile in fill order
        self.col, self.row = col_of_slot[first], row_of_slot[first]
        self.n_cols, self.n_rows = n_cols, n_rows
        self.at = np.full(n_cols * n_rows, -1)  # tile at grid position col * n_rows + row, -1: router only
        self.at[self.col * n_rows + self.row] = np.arange(len(first))
        self.start = np.r_[first, len(tile_of_slot)]

    def neighbourhood(self, cores: np.ndarray, w: sparse.csr_array, tile_of_core: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(core, slot) pairs, grouped by core, of every slot in the core's neighbourhood: the tiles
        next to (on the mesh or in fill order) or equal to its own tile or the tile of a core it
        exchanges packets with, its own tile excluded."""
        n_tiles = len(self.col)
        size = np.diff(w.indptr)[cores]
        partner = w.indices[_ranges(w.indptr[cores], size)]
        core = np.concatenate([cores, np.repeat(cores, size)]).astype(np.int64)
        centre = np.unique(core * n_tiles + tile_of_core[np.concatenate([cores, partner])])
        core, centre = np.divmod(centre, n_tiles)
        col = self.col[centre, None] + _STEPS[:, 0]
        row = self.row[centre, None] + _STEPS[:, 1]
        on_grid = (col >= 0) & (col < self.n_cols) & (row >= 0) & (row < self.n_rows)
        tile = np.where(on_grid, self.at[np.where(on_grid, col * self.n_rows + row, 0)], -1)
        tile = np.concatenate([tile, centre[:, None] - 1, np.where(centre + 1 < n_tiles, centre + 1, -1)[:, None]], axis=1)
        core = np.broadcast_to(core[:, None], tile.shape)
        keep = (tile >= 0) & (tile != tile_of_core[core])
        core, tile = np.divmod(np.unique(core[keep] * n_tiles + tile[keep]), n_tiles)
        size = self.start[tile + 1] - self.start[tile]
        return np.repeat(core, size), _ranges(self.start[tile], size)


def physical_slots(placement: Placement, chip: Chip) -> np.ndarray:
    """The physical slot (chip * cores_per_chip + core index) of every placed core: the inverse of the slot geometry."""
    row, gcol, in_tile = _slot_geometry(chip, placement.n_chips)
    key = lambda r, c, t: (np.asarray(c, np.int64) * chip.mesh_rows + r) * chip.cores_per_tile + t  # noqa: E731
    table = key(row, gcol, in_tile)
    order = np.argsort(table)
    return order[np.searchsorted(table[order], key(placement.tile_row, placement.global_col, placement.slot))]
