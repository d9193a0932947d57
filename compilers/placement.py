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

Algorithm. Start from the serpentine fill (core i in slot i, so a chip is filled before the
next is used and consecutive cores are in the same or adjacent tiles), then run a seeded,
deterministic best-improvement local search over pairwise swaps of the contents of two slots
(a core with another core or with an empty slot, across chips too). With W = traffic +
traffic^T (zero diagonal), D[u, v] the hop cost between tiles u and v, t_a the tile of core a
and C[a, u] = sum_k W[a, k] D[u, t_k] the cost core a would pay in tile u, swapping a with the
content x of a slot in tile u changes the cost by

    delta = C[a, u] - C[a, t_a] + C[x, t_a] - C[x, u] + 2 W[a, x] D[t_a, u]

(only the first two terms when the slot is empty). The hop cost is separable, so C is held
as C[y, u] = ew * P[y, col_u] + ns * Q[y, row_u] with P[y, g] = sum_k W[y, k] |g - col_k|
over global columns and Q[y, r] = sum_k W[y, k] |r - row_k| over rows. Each pass visits the
cores in a seeded random order in blocks, evaluates delta for every (core, slot) pair of a
block at once, re-checks each block's best proposals against the current state and applies
those that still lower the cost by more than a relative 1e-10. A swap changes P and Q by rank-one terms
(W[:, a] - W[:, x]) (|g - col_u| - |g - col_a|); these are buffered and folded in with one
matrix product every few dozen swaps, and P, Q are recomputed exactly at the start of every
pass. A pass that applies no swap ends the search (no single swap improves: a 2-swap local
optimum), as does reaching `iterations` passes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.hw_models.target import Chip

__all__ = ["Placement", "place", "placement_cost"]

# Cores evaluated together in one vectorised block; the block shrinks for large meshes so
# that a block's (rows x slots) temporaries stay around a few MB.
_BLOCK_ELEMENTS = 1 << 17
_MIN_BLOCK = 8
_MAX_BLOCK = 128
# A swap is applied only if it lowers the cost by more than this fraction of the current cost,
# far above the rounding error of the incrementally updated P, Q.
_REL_TOL = 1e-10
# Applied swaps are kept as a low-rank correction to P, Q and folded in every _RANK swaps.
_RANK = 32


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Placement:
    """Where each logical core sits. Per-core int64 arrays, indexed by logical core 0..n-1:

    chip (0..n_chips-1), tile_row (0..mesh_rows-1), tile_col (column within its chip,
    0..mesh_cols-1), global_col = chip * mesh_cols + tile_col, slot (physical core within its
    tile, 0..cores_per_tile-1). cost_before / cost_after: the objective of the serpentine start
    and of the returned placement under `hop_costs` = (east-west, north-south) cost per hop.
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


def placement_cost(traffic: np.ndarray, global_col: np.ndarray, row: np.ndarray, ew: float, ns: float) -> float:
    """sum_ij traffic[i, j] * (ew * |col_i - col_j| + ns * |row_i - row_j|), without an n x n temporary per term."""
    gc = global_col.astype(np.float64)
    r = row.astype(np.float64)
    total = 0.0
    step = max(1, (1 << 22) // max(len(gc), 1))
    for lo in range(0, len(gc), step):  # row blocks bound the temporaries
        hi = lo + step
        d = ew * np.abs(gc[lo:hi, None] - gc[None, :]) + ns * np.abs(r[lo:hi, None] - r[None, :])
        total += float(np.sum(traffic[lo:hi] * d))
    return total


def _check_traffic(traffic: np.ndarray, n: int | None = None) -> np.ndarray:
    t = np.asarray(traffic)
    if t.ndim != 2 or t.shape[0] != t.shape[1]:
        raise SnnmapError(f"traffic has shape {t.shape}; pass a square n x n matrix of packets per timestep")
    if n is not None and t.shape[0] != n:
        raise SnnmapError(f"traffic is {t.shape[0]} x {t.shape[0]} but the placement has {n} cores; pass an {n} x {n} matrix")
    if not (np.issubdtype(t.dtype, np.number) or t.dtype == np.bool_) or np.iscomplexobj(t):
        raise SnnmapError(f"traffic has dtype {t.dtype}; pass a real-valued matrix")
    t = t.astype(np.float64, copy=False)
    if not np.all(np.isfinite(t)):
        raise SnnmapError("traffic contains NaN or infinite values; pass finite packet rates")
    if t.size and t.min() < 0:
        raise SnnmapError(f"traffic contains a negative rate ({t.min()}); packet rates must be >= 0")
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

    Serpentine start, then at most `iterations` local-search passes (None: until a pass finds
    no improving swap; 0: the serpentine fill). Deterministic for a given seed. ``slots``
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

    slot_of_core = np.arange(n) if slots is None else np.asarray(slots, np.int64)  # serpentine start
    cost_before = placement_cost(t, gcol_of_slot[slot_of_core], row_of_slot[slot_of_core], ew, ns)
    passes = swaps = 0
    if slots is None and iterations != 0 and cost_before > 0 and n_tiles > 1:
        slot_of_core, passes, swaps = _local_search(
            t, gcol_of_slot, row_of_slot, (ew, ns), n_chips * chip.mesh_cols, chip.mesh_rows,
            np.random.default_rng(seed), iterations,
        )

    sl = slot_of_core
    k = gcol_of_slot[sl] // chip.mesh_cols
    gcol = gcol_of_slot[sl]
    row = row_of_slot[sl]
    cost_after = cost_before if swaps == 0 else placement_cost(t, gcol, row, ew, ns)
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


def _group_sums(w: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """A[y, g] = sum over cores k with group[k] == g of w[y, k], in O(n^2)."""
    order = np.argsort(group, kind="stable")
    groups, starts = np.unique(group[order], return_index=True)
    a = np.zeros((w.shape[0], n_groups))
    a[:, groups] = np.add.reduceat(w[:, order], starts, axis=1)
    return a


def _local_search(
    t: np.ndarray,
    col_of_slot: np.ndarray,
    row_of_slot: np.ndarray,
    hop_costs: tuple[float, float],
    n_cols: int,
    n_rows: int,
    rng: np.random.Generator,
    iterations: int | None,
) -> tuple[np.ndarray, int, int]:
    """Pairwise-swap local search; returns (slot of each core, passes, swaps). See the module docstring.

    The hop cost is separable, so C[y, u] = ew * P[y, col_u] + ns * Q[y, row_u] with
    P[y, g] = sum_k W[y, k] |g - col_k| (one column per global mesh column) and
    Q[y, r] = sum_k W[y, k] |r - row_k|; PQ = [P | Q] is kept instead of C, so that a swap
    costs O(n * (columns + rows)) rather than O(n * tiles).
    """
    n = t.shape[0]
    ew, ns = hop_costs
    n_slots = col_of_slot.shape[0]
    # Index n is a dummy "empty" core: zero traffic, so empty slots need no special case.
    w = np.zeros((n + 1, n + 1))
    w[:n, :n] = t + t.T
    np.fill_diagonal(w, 0.0)
    item_at_slot = np.full(n_slots, n)
    item_at_slot[:n] = np.arange(n)
    slot_of_core = np.arange(n)
    qcol = n_cols + row_of_slot  # column of PQ holding Q for each slot's row
    grid_c = np.arange(n_cols, dtype=np.float64)
    grid_r = np.arange(n_rows, dtype=np.float64)
    abs_c = np.abs(grid_c[:, None] - grid_c[None, :])
    abs_r = np.abs(grid_r[:, None] - grid_r[None, :])
    block = int(np.clip(_BLOCK_ELEMENTS // n_slots, _MIN_BLOCK, _MAX_BLOCK))
    width = n_cols + n_rows
    tiles, tile_of_slot = np.unique(col_of_slot * n_rows + row_of_slot, return_inverse=True)
    tile_col, tile_row = tiles // n_rows, tiles % n_rows
    tile_to_slot = ew * np.abs(tile_col[:, None] - col_of_slot[None, :]) + ns * np.abs(tile_row[:, None] - row_of_slot[None, :])  # D[tile, tile of slot]

    passes = swaps = 0
    while iterations is None or passes < iterations:
        passes += 1
        core_col, core_row = col_of_slot[slot_of_core], row_of_slot[slot_of_core]
        pq = np.zeros((n + 1, width))
        pq[:n, :n_cols] = _group_sums(w[:n, :n], core_col, n_cols) @ abs_c
        pq[:n, n_cols:] = _group_sums(w[:n, :n], core_row, n_rows) @ abs_r
        cost = 0.5 * float(np.sum(ew * pq[np.arange(n), core_col] + ns * pq[np.arange(n), n_cols + core_row]))
        if cost <= 0:
            break
        tol = _REL_TOL * cost
        applied = 0
        u = np.zeros((n + 1, _RANK))  # pending updates: the current PQ is pq + u[:, :m] @ v[:m]
        v = np.zeros((_RANK, width))
        m = 0
        order = rng.permutation(n)
        for lo in range(0, n, block):
            rows = order[lo : lo + block]
            b = len(rows)
            sa = slot_of_core[rows]
            ca, ra, ta = col_of_slot[sa], row_of_slot[sa], tile_of_slot[sa]  # (B,) position and tile of the block's cores
            items = item_at_slot  # (S,) content of each slot, n when empty
            prow = pq[rows] + u[rows, :m] @ v[:m]  # (B, width) current PQ of the block's cores
            at_tile = ew * prow[:, tile_col] + ns * prow[:, n_cols + tile_row]  # C[a, tile], (B, tiles)
            at_slot = at_tile[:, tile_of_slot]  # C[a, tile of slot]
            at_home = at_tile[np.arange(b), ta]  # C[a, t_a]
            cols = np.concatenate([ca, n_cols + ra])
            pcol = pq[:, cols] + u[:, :m] @ v[:m, cols]  # (n+1, 2B) current PQ at the block's tiles
            x_at_a = (ew * pcol[:, :b] + ns * pcol[:, b:])[items].T  # C[x, t_a], (B, S)
            own = ew * (pq[items, col_of_slot] + np.einsum("sk,ks->s", u[items, :m], v[:m, col_of_slot]))
            own += ns * (pq[items, qcol] + np.einsum("sk,ks->s", u[items, :m], v[:m, qcol]))  # C[x, t_x]
            delta = at_slot - at_home[:, None] + x_at_a - own[None, :] + 2.0 * w[rows][:, items] * tile_to_slot[ta]
            best = np.argmin(delta, axis=1)
            gain = delta[np.arange(b), best]
            for idx in np.flatnonzero(gain < -tol):  # re-check against the state after earlier swaps
                a, s = int(rows[idx]), int(best[idx])
                sa_now = int(slot_of_core[a])
                c1, r1 = int(col_of_slot[sa_now]), int(row_of_slot[sa_now])
                c2, r2 = int(col_of_slot[s]), int(row_of_slot[s])
                if c1 == c2 and r1 == r2:
                    continue
                x = int(item_at_slot[s])
                # PQ entries of C[a, t_s], C[a, t_a], C[x, t_a], C[x, t_s]
                r8 = np.array([a, a, a, a, x, x, x, x])
                k8 = np.array([c2, n_cols + r2, c1, n_cols + r1, c1, n_cols + r1, c2, n_cols + r2])
                e8 = pq[r8, k8] + np.einsum("jk,kj->j", u[r8, :m], v[:m, k8])
                e4 = ew * e8[0::2] + ns * e8[1::2]
                d = e4[0] - e4[1] + e4[2] - e4[3] + 2.0 * w[a, x] * (ew * abs(c1 - c2) + ns * abs(r1 - r2))
                if not d < -tol:
                    continue
                # a moves to (c2, r2), x to (c1, r1): PQ += (w[:, a] - w[:, x]) [|g - c2| - |g - c1|, |r - r2| - |r - r1|]
                if m == _RANK:
                    pq += u @ v
                    m = 0
                u[:, m] = w[a] - w[x]  # w is symmetric: rows are columns
                v[m, :n_cols] = abs_c[c2] - abs_c[c1]
                v[m, n_cols:] = abs_r[r2] - abs_r[r1]
                m += 1
                item_at_slot[sa_now], item_at_slot[s] = x, a
                slot_of_core[a] = s
                if x < n:
                    slot_of_core[x] = sa_now
                applied += 1
        swaps += applied
        if applied == 0:
            break
    return slot_of_core, passes, swaps


def physical_slots(placement: Placement, chip: Chip) -> np.ndarray:
    """The physical slot (chip * cores_per_chip + core index) of every placed core: the inverse of the slot geometry."""
    row, gcol, in_tile = _slot_geometry(chip, placement.n_chips)
    key = lambda r, c, t: (np.asarray(c, np.int64) * chip.mesh_rows + r) * chip.cores_per_tile + t  # noqa: E731
    table = key(row, gcol, in_tile)
    order = np.argsort(table)
    return order[np.searchsorted(table[order], key(placement.tile_row, placement.global_col, placement.slot))]
