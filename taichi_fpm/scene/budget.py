"""Memory budget of a scene, before anything is allocated: the particle estimate and the bytes
the solver's fields take per particle.  A scene that would not fit is refused at loading.
"""
from __future__ import annotations

import math
import os
from fractions import Fraction

from .schema import Scene, SceneError

MEMORY_FRACTION = 0.8        # refuse a scene whose fields need more of the available memory


def count_text(n: int) -> str:
    if n < 10**15:
        return f"{n:,}"
    digits = len(str(n))
    return f"{int(str(n)[:3]) / 100:.2f}e{digits - 1}"


def _cells(lo: float, hi: float, dx: float) -> int:
    """Lattice points on [lo, hi] at spacing dx (exact when the quotient overflows)."""
    q = (hi - lo) / dx
    return (int(q) if math.isfinite(q) else int(Fraction(hi - lo) / Fraction(dx))) + 1


def estimate_particles(s: Scene) -> int:
    """Upper estimate of fluid + wall + dummy particles, before anything is allocated."""
    dx = s.discretisation.dx
    fluid = sum(math.prod(_cells(lo, hi, dx) for lo, hi in zip(b.lower, b.upper))
                for b in s.fluid_blocks)
    layers = 1 + (s.discretisation.dummy_layers or math.ceil(s.discretisation.support_ratio))
    shell = math.prod(_cells(lo, hi, dx) + 2 * layers
                      for lo, hi in zip(s.container.lower, s.container.upper)) - \
        math.prod(_cells(lo, hi, dx) for lo, hi in zip(s.container.lower, s.container.upper))
    obst = sum(math.prod(_cells(lo, hi, dx) for lo, hi in zip(b.lower, b.upper))
               for b in s.obstacles)
    return fluid + max(shell, 0) + obst


# ----------------------------------------------------------------------------- memory
def default_capacity(dim: int, support_ratio: float) -> int:
    """Neighbour-list capacity: 1.6x the lattice count inside the support, plus a margin.
    Defined here (no Taichi) for the memory estimate; fields.py sizes the lists with it."""
    r = support_ratio
    ball = math.pi * r * r if dim == 2 else 4.0 / 3.0 * math.pi * r ** 3
    return int(math.ceil(1.6 * ball)) + 8 if ball < 1e18 else 10**18


def bytes_per_particle(dim: int, max_neighbours: int, precision: str = "f64") -> int:
    """Bytes that ``fields.Fields`` (and the cell list) allocate per particle of capacity.

    F = 8 (f64) or 4 (f32) bytes per float, I = 4 per i32, K = neighbour capacity, d = dim,
    nb = 6 (2D) or 10 (3D) quadratic basis terms:

    ======================  ===========================  ================================
    field                   per particle                 2D f64, K = 54 (ratio 3)
    ======================  ===========================  ================================
    state sorted backup     3 x ((3d + 1) F + 4 I)       3 x (56 + 16) = 216
      (Particle: x v normal p, kind id anchor body)
    index_of nnbr active    14 I                         56
    stencil n_usable row
    surface partner ncol;
    cell_id perm redo
    changed (neighbours.py)
    mg_cell
    mg_cv                   d I                          8
    nbr c_col               2 K I                        432
    c_pre (f32 always)      K x 4                        216
    c_grad, c_lap, c_row,   (d + 3) K F                  2160
      w_nbr
    mls_L g0 H m            (nb^2 + 2 nb + d nb) F       (36 + 12 + 12) x 8 = 480
    rhs sol, 10 Krylov      13 F                         104
      (4 for the multigrid),
      mg_w
    u_tilde grad_n dr dv    (6 d + 1) F                  104
      moment v_slip nsum
    fill_at fill_gap        (d + 1) F + 2 I              32
      fill_rank free_slot
      (holes.py)
    ======================  ===========================  ================================

    2D f64 at ratio 3: 3808 bytes; 3D f64 at ratio 3 (K = 189): 13192 bytes.  Plus, per
    particle, 40 bytes per 64 of the block partial sums and the hole filling's block counts,
    added by :func:`estimate_memory` (and the lanes' sums, 32 sqrt(capacity / 64) bytes in
    all: left out).
    """
    F, I, K, d = (8 if precision == "f64" else 4), 4, max_neighbours, dim
    nb = 6 if dim == 2 else 10
    struct = (3 * d + 1) * F + 4 * I
    return (3 * struct + 14 * I + d * I + 2 * K * I + 4 * K + (d + 3) * K * F
            + (nb * nb + 2 * nb + d * nb) * F + 13 * F + (6 * d + 1) * F
            + (d + 1) * F + 2 * I)


def bytes_per_cell(dim: int, precision: str = "f64") -> int:
    """Bytes per cell of the grid: the cell list's count, start, cursor and merge marks (4 I), and the
    multigrid's levels (at most twice the cells of the grid: a 3^d stencil, right side, two
    unknowns and an inverse diagonal per cell, and its place in the list of active cells)."""
    F = 8 if precision == "f64" else 4
    return 4 * 4 + 2 * ((3 ** dim + 4) * F + 4)


def estimate_memory(s: Scene, particles: int | None = None) -> int:
    """Bytes the fields of a run of ``s`` will take, from the particle estimate.

    Per-particle fields (:func:`bytes_per_particle`) times the particle estimate, plus the
    block partial sums (4 f64 per 64 particles), the hole filling's block counts (2 i32 per
    64) and the per-cell fields
    (:func:`bytes_per_cell`) over the container, its dummy layers and, for an open top, three
    heights of headroom.
    """
    d = s.discretisation
    n = estimate_particles(s) if particles is None else particles
    k = d.max_neighbours or default_capacity(s.dimension, d.support_ratio)
    total = n * bytes_per_particle(s.dimension, k, s.precision) + (n // 64 + 1) * (4 * 8 + 2 * 4)
    h0 = d.support_ratio * d.dx * (1.0 + 1e-6)
    depth = ((d.dummy_layers or math.ceil(d.support_ratio)) + 2) * d.dx
    cells = 1
    for i, (lo, hi) in enumerate(zip(s.container.lower, s.container.upper)):
        lo, hi = lo - depth, hi + depth + (3.0 * (hi - lo) if s.container.open_top and
                                            i == s.dimension - 1 else 0.0)
        q = (hi - lo) / h0
        cells *= (int(q) if math.isfinite(q) else 10**308) + 1
    return total + bytes_per_cell(s.dimension, s.precision) * (cells + 1)


def available_memory() -> int | None:
    """Bytes of memory available to a run now (Linux MemAvailable, else the physical memory),
    or None if unknown.  Tests monkeypatch this."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _gib(b: int) -> str:
    if b < 2**30:
        return f"{b / 2**20:,.1f} MiB"
    return f"{b / 2**30:,.1f} GiB" if b < 2**30 * 10**15 else f"{count_text(b // 2**30)} GiB"


def check_memory(s: Scene, particles: int):
    avail = available_memory()
    if not avail or avail <= 0:
        return
    need = estimate_memory(s, particles)
    if need > MEMORY_FRACTION * avail:
        k = s.discretisation.max_neighbours or default_capacity(s.dimension,
                                                                s.discretisation.support_ratio)
        raise SceneError(s.source, "discretisation.dx",
                         f"asks for about {count_text(particles)} particles needing about "
                         f"{_gib(need)} ({bytes_per_particle(s.dimension, k, s.precision):,} "
                         f"bytes each, {k} neighbours, {s.precision}); this machine has "
                         f"{_gib(avail)} available (a run may use "
                         f"{MEMORY_FRACTION:.0%}): use a larger dx")
