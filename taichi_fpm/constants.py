"""Constants shared by every layer: particle kinds, stencil and row codes, diagnostics slots,
limits.  This module is the bottom of the package: it imports nothing of the project.
"""

# -- particle kinds ------------------------------------------------------------------------------
# ESCAPED: fluid that left the cell grid or the flow (solver.max_speed); it is kept, frozen
# where it left, counted, and takes no part in anything.  MERGED: a fluid point merged into a
# closer neighbour (docs/method.md §5): a free slot, out of the flow.  Every kind from ESCAPED
# on is out of the flow (kernels test ``kind >= ESCAPED``).
FLUID, WALL, DUMMY, ESCAPED, MERGED = 0, 1, 2, 3, 4
KINDS = (FLUID, WALL, DUMMY, ESCAPED, MERGED)
KIND_NAMES = {FLUID: "fluid", WALL: "wall", DUMMY: "dummy", ESCAPED: "escaped",
              MERGED: "merged"}

# -- MLS stencils (docs/method.md §2) -------------------------------------------------------------
STENCIL_QUADRATIC, STENCIL_LINEAR, STENCIL_NONE = 0, 1, 2
WEIGHTS = {"gaussian": 0, "spline4": 1, "bump": 2}      # run-time codes of the MLS weights
MODES = {"diffuse": 0, "full": 1}                        # and of the derivative modes
GAUSS_ALPHA = 6.25                                       # w = exp(-GAUSS_ALPHA q^2)

# -- pressure-equation row types (docs/method.md §1.6) ---------------------------------------------
ROW_NONE, ROW_INTERIOR, ROW_DIRICHLET, ROW_NEUMANN, ROW_EXTRAPOLATED = 0, 1, 2, 3, 4

# -- what a rebuild after merges redoes (Fields.redo bits) and what it changed (Fields.changed) ----
# Only the particles whose inputs a merge changed are rebuilt (neighbours.CellList.refresh,
# surface.SurfaceDetector.detect_near_merges, stencils.Stencils.build): the same bits as a
# full rebuild, at a fraction of its cost.
REDO_LIST, REDO_SUMS, REDO_STENCIL, REDO_WAS_SURFACE = 1, 2, 4, 8
CHANGED_ACTIVE = 1

# -- parallel scans and sums -----------------------------------------------------------------------
SCAN_BLOCK = 1024            # cells per block of the cell list's parallel scan

# -- the multigrid preconditioner of the pressure solve (docs/method.md §1.7) --------------------------
MG_LEVELS = 12               # cell levels at most (a 4096^3 grid)
MG_COARSEST = 64             # cells of the coarsest grid, solved by a dense LU

# -- slots of the per-step diagnostics field (Fields.diag) ------------------------------------------
(D_UMAX, D_SURFACE, D_FALLBACK, D_BALLISTIC, D_PENETRATION, D_NSUM, D_NINTERIOR, D_DRY, D_NAN,
 D_NAN_AT, D_SHIFT_MAX, D_MIN_GAP, D_FAST, D_FAST_AT, D_FAST_SPEED, D_UMAX_HELD,
 D_FREE_RATE, D_FALLBACK_INTERIOR, D_ILL_POSED_LEFT) = range(19)
N_DIAG = 32

# -- limits --------------------------------------------------------------------------------------
MAX_OBSTACLES = 8            # obstacle boxes the fields hold (body 0 is the container)
MAX_PARTICLES = 50_000_000   # a scene asking for more is refused before anything is allocated
INT_LIMIT = 2**31 - 1        # integer keys end up in i32 Taichi fields
