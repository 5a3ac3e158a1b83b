"""All Taichi fields of a simulation, defined in one place and sized once.

Fields are allocated for a capacity and used for ``n[None]`` particles, so one set of fields
(and one compilation of every kernel over them) serves many particle clouds of the same
dimension (:mod:`.pool` hands them out).  No field is scratch space for another quantity.
"""
import math

import numpy as np
import taichi as ti
from taichi.lang.util import to_numpy_type

from ..constants import FLUID, MAX_OBSTACLES, MG_COARSEST, MG_LEVELS, N_DIAG, SCAN_BLOCK
from . import backend


def parameter_struct(dim: int):
    """The kernels' parameters (:class:`~.params.Parameters`) as one Taichi struct."""
    vec = ti.types.vector(dim, float)
    i32 = ti.i32
    return ti.types.struct(
        dx=float, h0=float, rho=float, nu=float, g=vec,
        weight=i32, mode=i32, pivot=float, min_quadratic=i32, wall_linear=i32,
        n0=float, beta=float, sparse=float, asymmetry=float,
        cone=float, guard=float, slip=i32, extrapolate=i32,
        speed_limit=float, cfl_h0=float, cfl_ballistic=float, shifting=i32,
        shift_coefficient=float, shift_limit=float, velocity_filter=float, merge=float)


@ti.data_oriented
class Fields:
    """Particle state, neighbour lists, stencils and solver vectors."""

    def __init__(self, dim: int, capacity: int, max_neighbours: int, max_cells: int):
        self.dim, self.capacity, self.max_neighbours = dim, capacity, max_neighbours
        vec = ti.types.vector(dim, float)
        self.vec = vec
        # Persistent per-particle state: reordered as one struct by the neighbour search.
        # anchor: for a dummy, the id of the wall particle it backs (-1 otherwise)
        # body: the solid a wall or dummy belongs to (0 container, b obstacle b; -1 fluid)
        self.Particle = ti.types.struct(x=vec, v=vec, p=float, normal=vec, kind=ti.i32,
                                        id=ti.i32, anchor=ti.i32, body=ti.i32)
        self.index_of = ti.field(ti.i32, shape=capacity)  # id -> current (cell-order) index
        # One array per member (SOA): the neighbour loops read x or v of ~30 neighbours a
        # particle, and with the struct's members side by side each read pulled in the whole
        # 72-byte (2D) or 96-byte (3D) struct.
        self.state = self.Particle.field(shape=capacity, layout=ti.Layout.SOA)
        self.sorted = self.Particle.field(shape=capacity, layout=ti.Layout.SOA)   # cell order
        self.backup = self.Particle.field(shape=capacity, layout=ti.Layout.SOA)   # for retries
        self.n = ti.field(ti.i32, shape=())

        # Run-time parameters (params.py), so that kernels compile once per dimension
        self.prm = parameter_struct(dim).field(shape=())

        # Neighbour lists: slot 0 is the particle itself.
        self.nbr = ti.field(ti.i32, shape=(capacity, max_neighbours))
        self.nnbr = ti.field(ti.i32, shape=capacity)
        # w(|x_j - x_i| / h0) of each listed pair at the positions the lists were built at:
        # the kernel sum, the moments and the coefficients each need it (an exp a pair)
        self.w_nbr = ti.field(float, shape=(capacity, max_neighbours))
        self.overflow = ti.field(ti.i32, shape=())      # largest count that did not fit
        self.overflow_at = ti.field(ti.i32, shape=())   # a particle whose list overflowed

        # Cell list (neighbours.py): cells as wide as the support; the particles sorted by cell,
        # so the particles of cell c are start[c] .. start[c + 1] - 1
        self.max_cells = max_cells
        self.grid_lo = ti.Vector.field(dim, float, shape=())
        self.grid_n = ti.Vector.field(dim, ti.i32, shape=())
        self.cell_size = ti.field(float, shape=())
        self.cell_count = ti.field(ti.i32, shape=max_cells)
        self.cell_start = ti.field(ti.i32, shape=max_cells + 1)
        self.cell_cursor = ti.field(ti.i32, shape=max_cells)
        self.scan_block = ti.field(ti.i32, shape=max_cells // SCAN_BLOCK + 1)
        self.cell_id = ti.field(ti.i32, shape=capacity)
        # since the last update: the cells of points a merge changed, and whether a merge moved
        # a point out of its cell (then the lists need a full update, with a new order)
        self.touched = ti.field(ti.i32, shape=max_cells)
        self.cell_moved = ti.field(ti.i32, shape=())
        # a rebuild after merges: what each particle redoes (REDO_* bits), which of its
        # outputs changed (CHANGED_* bits), and whether any particle's ``active`` changed
        self.redo = ti.field(ti.i32, shape=capacity)
        self.changed = ti.field(ti.i32, shape=capacity)
        self.active_changed = ti.field(ti.i32, shape=())
        self.perm = ti.field(ti.i32, shape=capacity)
        self.escaped = ti.field(ti.i32, shape=())      # fluid that left the grid this update
        self.escaped_at = ti.field(ti.i32, shape=())   # one of them (id)
        self.lost = ti.field(ti.i32, shape=())         # walls or dummies outside: a bug
        self.nonfinite = ti.field(ti.i32, shape=())    # NaN/inf positions (the id in lost_at)
        self.lost_at = ti.field(ti.i32, shape=())

        # Stencils: (D u)_i = sum_k c[i, k] u[nbr[i, k]]
        self.active = ti.field(ti.i32, shape=capacity)  # takes part in stencils and the PPE
        self.c_grad = ti.Vector.field(dim, float, shape=(capacity, max_neighbours))
        self.c_lap = ti.field(float, shape=(capacity, max_neighbours))
        self.stencil = ti.field(ti.i32, shape=capacity)  # STENCIL_* status
        self.n_usable = ti.field(ti.i32, shape=capacity)  # points in the fit (itself included)
        nb = 6 if dim == 2 else 10
        self.mls_L = ti.Matrix.field(nb, nb, float, shape=capacity)   # Cholesky factor of S
        self.mls_g0 = ti.Vector.field(nb, float, shape=capacity)      # S^-1 e0
        self.mls_H = ti.Matrix.field(dim, nb, float, shape=capacity)  # rows g_a (- h_a)
        self.mls_m = ti.Vector.field(nb, float, shape=capacity)       # Laplacian functional

        # Pressure solve (bicgstab.py): row coefficients, right side and Krylov vectors
        self.row = ti.field(ti.i32, shape=capacity)      # ROW_* type
        # c_row is compact: the row's non-zero coefficients first, in neighbour order, at the
        # columns c_col, ncol of them (0 for an identity row: p_i = b_i); c_pre is c_row in
        # f32 for the preconditioner's sweeps (any fixed M will do there, and a sweep is
        # bound by the bytes it reads)
        self.c_row = ti.field(float, shape=(capacity, max_neighbours))
        self.c_col = ti.field(ti.i32, shape=(capacity, max_neighbours))
        self.c_pre = ti.field(ti.f32, shape=(capacity, max_neighbours))
        self.ncol = ti.field(ti.i32, shape=capacity)
        self.rhs = ti.field(float, shape=capacity)
        self.sol = ti.field(float, shape=capacity)
        self.kr = {name: ti.field(float, shape=capacity)
                   for name in ("r", "r0", "p", "v", "s", "t", "ph", "sh", "w", "g")}
        # Multigrid preconditioner (ppe/multigrid.py): level 1 the cells of the cell list, each
        # further level 2^d blocks of the cells of the last; each level's operator a 3^d-point
        # stencil on its grid, all levels in one array (level l from mg_offset[l]); the
        # coarsest grid (at most MG_COARSEST cells) is solved by a dense LU
        cap = 2 * max_cells + MG_COARSEST
        self.mg_A = ti.field(float, shape=(cap, 3 ** dim))
        self.mg_b = ti.field(float, shape=cap)         # right sides (restricted residuals)
        self.mg_x = ti.field(float, shape=cap)         # the level's correction, and the
        self.mg_y = ti.field(float, shape=cap)         # second buffer of its Jacobi sweeps
        self.mg_inv = ti.field(float, shape=cap)       # 1 / the diagonal (0: no live row)
        self.mg_active = ti.field(ti.i32, shape=cap)   # each level's cells with live rows
        self.mg_nact = ti.field(ti.i32, shape=MG_LEVELS + 2)   # and how many
        self.mg_offset = ti.field(ti.i32, shape=MG_LEVELS + 2)
        self.mg_n = ti.Vector.field(dim, ti.i32, shape=MG_LEVELS + 2)
        self.mg_cell = ti.field(ti.i32, shape=capacity)   # level-1 cell of each particle
        self.mg_cv = ti.Vector.field(dim, ti.i32, shape=capacity)  # ... and its coordinates
        self.mg_w = ti.field(float, shape=capacity)       # its row's Jacobi weight
        self.mg_box = ti.Vector.field(dim, ti.i32, shape=2)  # level 1: these grid cells
        self.mg_levels = ti.field(ti.i32, shape=())   # levels in use; < 0: no plan fits
        self.mg_lu = ti.field(float, shape=(MG_COARSEST, MG_COARSEST))
        self.mg_piv = ti.field(ti.i32, shape=MG_COARSEST)

        # Reductions accumulate in f64 where the backend has it (every one but Vulkan), also in
        # an f32 run: kernels declare their sums as ``acc`` (``ti.cast(0.0, f.acc)``), since a
        # sum declared ``0.0`` is f32 there whatever it adds (docs/method.md §8.1)
        self.acc = acc = ti.f64 if _f64_ok() else float
        self.scalars = ti.field(acc, shape=16)
        # per-block partial sums: reductions in a fixed order, so runs are reproducible
        self.block = 64
        self.partials = ti.field(acc, shape=(capacity // self.block + 1, 4))
        # ... summed by lanes, each a run of consecutive blocks, then the lanes in order: one
        # lane on a CPU (the plain block-order sum), about sqrt(blocks) on a GPU, so that no
        # thread there sums every block serially (bicgstab.py)
        blocks = capacity // self.block + 1
        self.max_lanes = int(math.isqrt(blocks - 1)) + 1
        self.lanes = ti.field(ti.i32, shape=())
        self.lane_sums = ti.field(acc, shape=(self.max_lanes, 4))

        # Time step (velocity.py, surface.py, cloud.py)
        self.u_tilde = ti.Vector.field(dim, float, shape=capacity)  # intermediate velocity
        # wall points: their free-slip velocity (walls.slip_velocity) for the derivatives of u
        self.v_slip = ti.Vector.field(dim, float, shape=capacity)
        self.nsum = ti.field(float, shape=capacity)                  # kernel sum, Eq. 28
        self.grad_n = ti.Vector.field(dim, float, shape=capacity)    # its gradient (shifting)
        # its first moment sum_j w_ij (r_j - r_i) over every counted neighbour: the cone
        # test's direction (surface.py)
        self.moment = ti.Vector.field(dim, float, shape=capacity)
        self.surface = ti.field(ti.i32, shape=capacity)              # free surface / dry wall
        # what a correction of the point cloud (shift, filter) moves each fluid
        # particle by and changes its velocity by, before it is applied
        self.dr = ti.Vector.field(dim, float, shape=capacity)
        self.dv = ti.Vector.field(dim, float, shape=capacity)
        # the nearest fluid point closer than the merge distance, or of an ill-posed row; after
        # the repair (step.py) partner >= 0 marks a row still ill posed
        self.partner = ti.field(ti.i32, shape=capacity)
        # hole filling (holes.py): each point's proposed new point and its emptiness (0:
        # none), the proposal's rank (-1: none), the free slots in order, per-block counts
        self.fill_at = ti.Vector.field(dim, float, shape=capacity)
        self.fill_gap = ti.field(float, shape=capacity)
        self.fill_rank = ti.field(ti.i32, shape=capacity)
        self.free_slot = ti.field(ti.i32, shape=capacity)
        self.fill_blocks = ti.field(ti.i32, shape=(capacity // self.block + 2, 2))
        self.count = ti.field(ti.i32, shape=())   # what a point-cloud kernel counts and returns
        self.diag = ti.field(float, shape=N_DIAG)                    # per-step diagnostics

        # Analytic geometry (penetration guard): container box and obstacle boxes
        self.max_obstacles = MAX_OBSTACLES
        self.box_lo = ti.Vector.field(dim, float, shape=self.max_obstacles + 1)
        self.box_hi = ti.Vector.field(dim, float, shape=self.max_obstacles + 1)
        self.n_obstacles = ti.field(ti.i32, shape=())
        # Prescribed rigid motion of each solid (motion.py): velocity and acceleration at the
        # new time level, and the displacement of this step
        self.body_u = ti.Vector.field(dim, float, shape=self.max_obstacles + 1)
        self.body_a = ti.Vector.field(dim, float, shape=self.max_obstacles + 1)
        self.body_step = ti.Vector.field(dim, float, shape=self.max_obstacles + 1)
        # rotating solids (rigid.py): flag, pivot now and before the step, rotation from the
        # reference configuration and this step's increment, angular velocity and acceleration
        nb = self.max_obstacles + 1
        self.body_rot = ti.field(ti.i32, shape=nb)
        self.body_c = ti.Vector.field(dim, float, shape=nb)
        self.body_c_old = ti.Vector.field(dim, float, shape=nb)
        self.body_R = ti.Matrix.field(dim, dim, float, shape=nb)
        self.body_dR = ti.Matrix.field(dim, dim, float, shape=nb)
        self.body_w = ti.Vector.field(3, float, shape=nb)
        self.body_al = ti.Vector.field(3, float, shape=nb)
        self.open_top = ti.field(ti.i32, shape=())

    def set_parameters(self, values: dict):
        """Fill the parameter struct (``Parameters.kernel_values()``)."""
        for k, v in values.items():
            getattr(self.prm, k)[None] = v

    def reset_bodies(self):
        """Every solid at rest and unturned (a reused set of fields keeps no earlier motion)."""
        for f in (self.body_u, self.body_a, self.body_step, self.body_c, self.body_c_old,
                  self.body_w, self.body_al, self.body_rot):
            f.fill(0)
        eye = np.eye(self.dim).tolist()
        for b in range(self.max_obstacles + 1):
            self.body_R[b], self.body_dR[b] = eye, eye


@ti.kernel
def backup_state(f: ti.template()):
    """Keep the state at the start of a step, so the step can be redone with a smaller dt."""
    for i in range(f.n[None]):
        f.backup[i] = f.state[i]


@ti.kernel
def restore_state(f: ti.template()):
    """Back to the state saved by backup_state (order and id map included)."""
    for i in range(f.n[None]):
        f.state[i] = f.backup[i]
        f.index_of[f.backup[i].id] = i


def _f64_ok() -> bool:
    try:
        return backend.current().arch != "vulkan"
    except RuntimeError:
        return True


def load_state(f: Fields, x, kind, normal=None, v=None, p=None, ids=None, anchor=None,
               body=None):
    """Copy a particle cloud (numpy arrays) into the fields; ids default to 0..n-1."""
    n = len(x)
    if n > f.capacity:
        raise ValueError(f"{n} particles exceed the field capacity {f.capacity}")
    dt = np.float64 if _is_f64() else np.float32
    pad = lambda a, shape: np.concatenate([a, np.zeros((f.capacity - n,) + shape, a.dtype)])
    zeros = np.zeros((n, f.dim))
    f.state.x.from_numpy(pad(np.asarray(x, dt), (f.dim,)))
    f.state.v.from_numpy(pad(np.asarray(zeros if v is None else v, dt), (f.dim,)))
    f.state.normal.from_numpy(pad(np.asarray(zeros if normal is None else normal, dt), (f.dim,)))
    f.state.p.from_numpy(pad(np.asarray(np.zeros(n) if p is None else p, dt), ()))
    f.state.kind.from_numpy(pad(np.asarray(kind, np.int32), ()))
    ids = np.arange(n) if ids is None else ids
    f.state.id.from_numpy(pad(np.asarray(ids, np.int32), ()))
    anchor = np.full(n, -1) if anchor is None else anchor
    f.state.anchor.from_numpy(pad(np.asarray(anchor, np.int32), ()))
    body = np.where(np.asarray(kind) == FLUID, -1, 0) if body is None else body
    f.state.body.from_numpy(pad(np.asarray(body, np.int32), ()))
    f.index_of.from_numpy(pad(np.argsort(ids).astype(np.int32), ()))
    f.n[None] = n


@ti.kernel
def _copy(src: ti.template(), out: ti.types.ndarray(), width: ti.template()):
    for i in range(out.shape[0]):
        if ti.static(width == 0):
            out[i] = src[i]
        else:
            for a in ti.static(range(width)):
                out[i, a] = src[i][a]


def _width(src) -> int:
    """A vector field's length, 0 for a scalar field."""
    return src.n if isinstance(src, ti.MatrixField) else 0


def read_first(src, n: int) -> np.ndarray:
    """The first n entries of a 1-D field (of scalars, or of vectors: then (n, dim)) as a new
    numpy array, by one launch in the step's own loop mode: ``to_numpy`` copies the whole
    capacity through Taichi's thread pool (130-170 us a call on the CPU, and the pool's
    wake-up slows the serial kernels after it)."""
    w = _width(src)
    out = np.empty((n, w) if w else (n,), to_numpy_type(src.dtype))
    if n:
        _copy(src, out, w)
    return out


def read_state(f: Fields) -> dict:
    """Particle state as numpy arrays (first n entries), in the current (cell) order."""
    n = f.n[None]
    return {k: read_first(getattr(f.state, k), n)
            for k in ("x", "v", "p", "normal", "kind", "id", "anchor", "body")}


def _is_f64() -> bool:
    return backend.current().precision == "f64"
