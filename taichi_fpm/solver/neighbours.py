"""Cell-list neighbour search by counting sort, with a physical reorder of the particle arrays.

Steps (all kernels; one host read at the end for the error flags):
  1. cell index of every particle, atomic count per cell;
  2. exclusive scan of the counts, in parallel blocks (Taichi's own prefix sum does not run on
     x64, and a serial loop over the cells runs on one thread of a GPU);
  3. scatter by atomic cursor, then a per-cell insertion sort by particle id, because the atomic
     scatter order changes from run to run and results must be reproducible;
  4. physical reorder of the particle struct into cell order (neighbours become near in memory);
  5. neighbour lists (slot 0 = the particle itself) of every non-dummy particle, all particles
     within the support radius, with a fixed capacity: overflow is an error, never a truncation.

After merges (``refresh``) only the lists next to the merged points are built again, where no
point left its cell: the same lists as a full update's.
"""


import math

import numpy as np
import taichi as ti

from ..constants import DUMMY, ESCAPED, FLUID, REDO_LIST, SCAN_BLOCK
from .fields import Fields
from .weights import weight_value


class NeighbourError(RuntimeError):
    pass


@ti.func
def cell_of(f: ti.template(), x):
    """The cell coordinates of position x (possibly outside the grid)."""
    return ti.cast(ti.floor((x - f.grid_lo[None]) / f.cell_size[None]), ti.i32)


@ti.func
def inside(f: ti.template(), c) -> ti.i32:
    ok = 1
    for a in ti.static(range(f.dim)):
        if c[a] < 0 or c[a] >= f.grid_n[None][a]:
            ok = 0
    return ok


@ti.func
def linear(f: ti.template(), c) -> ti.i32:
    idx = c[f.dim - 1]
    for a in ti.static(range(f.dim - 2, -1, -1)):
        idx = idx * f.grid_n[None][a] + c[a]
    return idx


@ti.func
def cell_index(f: ti.template(), x) -> ti.i32:
    """The linear index of x's cell, -1 outside the grid."""
    c = cell_of(f, x)
    lin = -1
    if inside(f, c):
        lin = linear(f, c)
    return lin


@ti.data_oriented
class CellList:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim
        self.ncells = 0
        self.begin_step()

    def begin_step(self) -> None:
        """Start the tally of escapes over the updates of one step: a step may update more
        than once (a rebuild after merges that moved a point out of its cell), and each
        update resets the device's counter."""
        self.escaped, self.escaped_id = 0, None

    # -- grid -----------------------------------------------------------------------------
    def set_grid(self, lo, hi, cell_size: float):
        """Cells of edge >= cell_size covering the box [lo, hi]."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        n = np.maximum(np.floor((hi - lo) / cell_size).astype(int) + 1, 1)
        total = int(np.prod(n))
        if total > self.f.max_cells:
            raise NeighbourError(f"grid of {total} cells exceeds the capacity {self.f.max_cells}")
        self.f.grid_lo[None] = lo.tolist()
        self.f.grid_n[None] = n.tolist()
        self.f.cell_size[None] = cell_size
        self.ncells = total
        self.lo, self.hi = lo, lo + n * cell_size

    @ti.func
    def cell_of(self, x):
        return cell_of(self.f, x)

    @ti.func
    def inside(self, c) -> ti.i32:
        return inside(self.f, c)

    @ti.func
    def linear(self, c) -> ti.i32:
        return linear(self.f, c)

    # -- counting sort ----------------------------------------------------------------------
    @ti.func
    def _count_cells(self, ncells):
        for c in range(ncells):
            self.f.cell_count[c] = 0
            self.f.touched[c] = 0
        self.f.cell_moved[None] = 0
        self.f.escaped[None] = 0
        self.f.lost[None] = 0
        self.f.nonfinite[None] = 0
        self.f.escaped_at[None] = 2147483647    # the smallest id is reported: reproducible logs
        self.f.lost_at[None] = 2147483647
        for i in range(self.f.n[None]):
            x = self.f.state[i].x
            c = self.cell_of(x)
            if not (ti.abs(x).max() < 1e30):         # NaN or inf: an error, not an escape
                ti.atomic_add(self.f.nonfinite[None], 1)
                ti.atomic_min(self.f.lost_at[None], self.f.state[i].id)
                c = ti.Vector.zero(ti.i32, self.dim)
            elif not self.inside(c):
                kind = self.f.state[i].kind
                if kind == FLUID:     # frozen where it left; counted by the simulation
                    ti.atomic_add(self.f.escaped[None], 1)
                    ti.atomic_min(self.f.escaped_at[None], self.f.state[i].id)
                    self.f.state[i].kind = ESCAPED
                    self.f.state[i].v = ti.Vector.zero(float, self.dim)
                    self.f.state[i].p = 0.0
                elif kind < ESCAPED:     # a wall or dummy outside: a bug
                    ti.atomic_add(self.f.lost[None], 1)
                    ti.atomic_min(self.f.lost_at[None], self.f.state[i].id)
                for a in ti.static(range(self.dim)):  # park it at the edge so the sort completes
                    c[a] = ti.min(ti.max(c[a], 0), self.f.grid_n[None][a] - 1)
            lin = self.linear(c)
            self.f.cell_id[i] = lin
            ti.atomic_add(self.f.cell_count[lin], 1)

    @ti.func
    def _scan_counts(self, ncells):
        """Exclusive scan of the counts into cell_start, in parallel blocks of SCAN_BLOCK
        cells: a scan within each block, a short serial scan of the block totals, then each
        cell adds its block's offset (integers: the same on any backend and thread count)."""
        B = ti.static(SCAN_BLOCK)
        nb = (ncells + B - 1) // B
        self.f.cell_start[0] = 0
        for b in range(nb):
            run = 0
            for c in range(b * B, ti.min((b + 1) * B, ncells)):
                run += self.f.cell_count[c]
                self.f.cell_start[c + 1] = run
            self.f.scan_block[b] = run
        ti.loop_config(serialize=True)
        for _ in range(1):
            off = 0
            for b in range(nb):
                t = self.f.scan_block[b]
                self.f.scan_block[b] = off
                off += t
        for c in range(ncells):
            end = self.f.cell_start[c + 1] + self.f.scan_block[c // B]
            self.f.cell_start[c + 1] = end
            self.f.cell_cursor[c] = end - self.f.cell_count[c]

    @ti.func
    def _scatter_ids(self):
        for i in range(self.f.n[None]):
            slot = ti.atomic_add(self.f.cell_cursor[self.f.cell_id[i]], 1)
            self.f.perm[slot] = i

    @ti.func
    def _sort_ids(self, ncells):
        for c in range(ncells):  # insertion sort by particle id: cells hold a few particles
            a, b = self.f.cell_start[c], self.f.cell_start[c + 1]
            for s in range(a + 1, b):
                v = self.f.perm[s]
                key = self.f.state[v].id
                t = s - 1
                while t >= a and self.f.state[self.f.perm[t]].id > key:
                    self.f.perm[t + 1] = self.f.perm[t]
                    t -= 1
                self.f.perm[t + 1] = v

    @ti.func
    def _reorder_state(self):
        for s in range(self.f.n[None]):
            self.f.sorted[s] = self.f.state[self.f.perm[s]]
        for s in range(self.f.n[None]):
            self.f.state[s] = self.f.sorted[s]
            self.f.index_of[self.f.sorted[s].id] = s

    # -- neighbour lists --------------------------------------------------------------------
    @ti.func
    def list_of(self, i, r2, cap: ti.template(), kind, h0):
        """Particle i's list (slot 0 itself) and weights: every particle in the flow within
        the support radius, cells in offset order, each cell's particles in cell order.
        The scan over the candidates has no branch on the test (it stores every candidate in
        the next free slot and counts it only if it passes: a third of them do, at random, so a
        branch there was mispredicted often), and the weights are taken after it, over the
        list."""
        cnt = 0
        if self.f.state[i].kind != DUMMY and self.f.state[i].kind < ESCAPED:
            xi = self.f.state[i].x
            self.f.nbr[i, 0] = i
            cnt = 1
            ci = self.cell_of(xi)
            for off in ti.grouped(ti.ndrange(*([(-1, 2)] * self.dim))):  # runtime loop: fast JIT
                c = ci + off
                if self.inside(c):
                    lin = self.linear(c)
                    for j in range(self.f.cell_start[lin], self.f.cell_start[lin + 1]):
                        r = self.f.state[j].x - xi
                        if cnt < cap:
                            self.f.nbr[i, cnt] = j
                        cnt += ti.cast((j != i) & (self.f.state[j].kind < ESCAPED) &
                                       (r.norm_sqr() < r2), ti.i32)
            self.f.w_nbr[i, 0] = weight_value(kind, 0.0)
            for k in range(1, ti.min(cnt, cap)):
                r = self.f.state[self.f.nbr[i, k]].x - xi
                self.f.w_nbr[i, k] = weight_value(kind, r.norm() / h0)
            if cnt > cap:
                ti.atomic_max(self.f.overflow[None], cnt)
                self.f.overflow_at[None] = i
        self.f.nnbr[i] = ti.min(cnt, cap)

    @ti.func
    def _lists(self, radius):
        self.f.overflow[None] = 0
        kind, h0 = self.f.prm[None].weight, self.f.prm[None].h0
        for i in range(self.f.n[None]):
            self.list_of(i, radius * radius, self.f.max_neighbours, kind, h0)

    @ti.kernel
    def _count(self, ncells: ti.i32):
        self._count_cells(ncells)

    @ti.kernel
    def _sort_and_list(self, ncells: ti.i32, radius: float, reorder: ti.template()):
        """Count the particles into cells, scan, and (``reorder``) sort them into cell order,
        then build the lists: the passes of a counting sort, one launch (most of them cost
        less than a launch)."""
        self._count_cells(ncells)
        self._scan_counts(ncells)
        if ti.static(reorder):
            self._scatter_ids()
            self._sort_ids(ncells)
            self._reorder_state()   # counts and cell starts are unchanged by the reorder
        self._lists(radius)

    @ti.kernel
    def _lists_near_merges(self, radius: float, ncells: ti.i32):
        """The lists of the particles in or next to a marked cell again (``redo`` = REDO_LIST
        for them, 0 for the rest: every candidate of the others is as it was), then the
        marks cleared.  Bit 1 of ``touched`` marks a cell, bit 2 the cells next to one."""
        self.f.overflow[None] = 0
        kind, h0 = self.f.prm[None].weight, self.f.prm[None].h0
        for lin in range(ncells):
            if self.f.touched[lin] & 1:
                c = ti.Vector.zero(ti.i32, self.dim)
                rest = lin
                for a in ti.static(range(self.dim)):
                    c[a] = rest % self.f.grid_n[None][a]
                    rest = rest // self.f.grid_n[None][a]
                for off in ti.grouped(ti.ndrange(*([(-1, 2)] * self.dim))):
                    if self.inside(c + off):
                        ti.atomic_or(self.f.touched[self.linear(c + off)], 2)
        for i in range(self.f.n[None]):
            self.f.redo[i] = 0
            c = self.cell_of(self.f.state[i].x)
            if self.inside(c):
                if self.f.touched[self.linear(c)] & 2:
                    self.f.redo[i] = REDO_LIST
                    self.list_of(i, radius * radius, self.f.max_neighbours, kind, h0)
        for lin in range(ncells):
            self.f.touched[lin] = 0

    @ti.kernel
    def reweigh(self):
        """The lists' weights ``w_nbr`` again, for weight parameters (``Fields.prm``: weight,
        h0) set after the lists were built; ``update`` fills them as it lists."""
        kind, h0 = self.f.prm[None].weight, self.f.prm[None].h0
        for i in range(self.f.n[None]):
            for k in range(self.f.nnbr[i]):
                r = self.f.state[self.f.nbr[i, k]].x - self.f.state[i].x
                self.f.w_nbr[i, k] = weight_value(kind, r.norm() / h0)

    def update(self, radius: float, reorder: bool = True) -> int:
        """Sort particles into cells (reordering them) and build the neighbour lists and
        their weights at the current positions, for the weight parameters already set.  Returns
        the number of fluid particles that left the grid in this update (now ESCAPED), and adds
        them to the step's tally (``escaped``, and the smallest id ``escaped_id``); a wall or
        dummy outside the grid is an error."""
        if radius > self.f.cell_size[None] * (1 + 1e-12):
            raise NeighbourError(f"support radius {radius} exceeds the cell size "
                                 f"{self.f.cell_size[None]}")
        self._sort_and_list(self.ncells, radius, bool(reorder))
        escaped, lost = self.f.escaped[None], self.f.lost[None]
        if self.f.nonfinite[None]:
            raise NeighbourError(f"{self.f.nonfinite[None]} particle(s) have a non-finite position "
                                 f"(e.g. particle id {self.f.lost_at[None]})")
        if lost:
            raise NeighbourError(f"{lost} wall or dummy particle(s) left the domain "
                                 f"{self.lo.round(6).tolist()}..{self.hi.round(6).tolist()} "
                                 f"(e.g. particle id {self.f.lost_at[None]})")
        self._check_overflow()
        if escaped:
            pid = int(self.f.escaped_at[None])
            self.escaped += escaped
            self.escaped_id = pid if self.escaped_id is None else min(self.escaped_id, pid)
        return escaped

    def refresh(self, radius: float) -> bool:
        """The lists again after merges (``PointCloud.merge_into`` marks the cells of the
        points it changes).  If no merge moved a point out of its cell, the cell order is
        what a full update would sort, so only the lists of the particles next to a marked
        cell are built: the same lists, bit for bit, as a full update's.  Then ``redo`` has
        REDO_LIST on those particles and True is returned; otherwise a full update is made
        (the particles reordered) and False is returned."""
        if self.f.cell_moved[None]:
            self.update(radius)
            return False
        self._lists_near_merges(radius, self.ncells)
        self._check_overflow()
        return True

    def _check_overflow(self):
        overflow = self.f.overflow[None]
        if overflow:
            i = self.f.overflow_at[None]
            raise NeighbourError(
                f"particle id {self.f.state[i].id} at {np.round(self.f.state[i].x.to_numpy(), 6)} "
                f"has {overflow} neighbours but the lists hold {self.f.max_neighbours}: raise "
                f"discretisation.max_neighbours (particles are clustering)")

    def order_is_sorted(self) -> bool:
        """Are the particles in cell order? (recomputes the cell ids; for tests)"""
        self._count(self.ncells)
        return bool(np.all(np.diff(self.f.cell_id.to_numpy()[:self.f.n[None]]) >= 0))


def cells_for_box(lo, hi, cell_size: float) -> int:
    n = [max(int(math.floor((b - a) / cell_size)) + 1, 1) for a, b in zip(lo, hi)]
    return int(np.prod(n))
