"""The scene schema: every key of a scene file, declared once with its type, unit, default and
a line of documentation.  Parsing (:mod:`.parse`), the error messages and ``docs/scenes.md``
(``taichi-fpm scene-docs``) are all driven by these declarations.
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, field

REQUIRED = MISSING


#: keys that were removed, and what replaced them (a scene that sets one is told so)
REMOVED_KEYS = {
    "discretisation.collision": "the collision guard was removed: fluid points closer than "
                                "discretisation.merge are merged instead (docs/solver-notes.md)",
    "discretisation.collision_passes": "the collision guard was removed: fluid points closer "
                                       "than discretisation.merge are merged instead "
                                       "(docs/solver-notes.md)",
    "free_surface.strong_asymmetry": "removed: no scene used it (docs/solver-notes.md, tenth "
                                     "round)",
    "free_surface.cone_directions": "removed: the 3D barrier case, the one scene that set it "
                                    "(fluid), runs to 3 s with the cone about -m alone "
                                    "(docs/solver-notes.md, twenty-first session)",
    "free_surface.cone_spray": "removed: the 3D barrier case, the one scene that set it, runs "
                               "to 3 s with every neighbour closing the cone "
                               "(docs/solver-notes.md, twenty-first session)",
    "free_surface.min_support": "removed: no scene used it; a fluid point without a fit flies "
                                "ballistically (docs/solver-notes.md, tenth round)",
    "free_surface.min_wet": "removed: a wall is wet while the fluid fills half its side of the "
                            "support (a count of neighbours kept corners dry under water; "
                            "docs/solver-notes.md)",
    "shifting.sparse": "removed: points without a quadratic fit are never shifted (the old "
                       "default, skip; docs/solver-notes.md, tenth round)",
    "solver.volume_correction": "removed: it held n/n0 but drove flow at rest and failed "
                                "sooner (docs/solver-notes.md, tenth round)",
    "solver.clamp_negative": "removed: the 3D barrier case, the one scene that set it, runs "
                             "to 3 s without it (docs/solver-notes.md, twenty-first session)",
    "solver.check_every": "removed: the solve stops at the first iteration under "
                          "solver.tolerance, tested on the device (docs/method.md §1.7)",
}


class SceneError(ValueError):
    """A scene file that cannot be run: the message names file, key path and expectation."""

    def __init__(self, source: str, path: str, message: str):
        self.source, self.path = source, path
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {message}")


def key(default=REQUIRED, *, kind: str, doc: str, unit: str = "", choices=None,
        positive=False, nonneg=False, minimum=None, maximum=None, item=None):
    """Declare a scene key.  ``kind``: float, int, bool, str, vector, vector_list, section, list."""
    meta = dict(kind=kind, doc=doc, unit=unit, choices=choices, positive=positive,
                nonneg=nonneg, minimum=minimum, maximum=maximum, item=item)
    if default is REQUIRED:
        return field(metadata=meta)
    if isinstance(default, type):  # a section class: default-constructed
        return field(default_factory=default, metadata=meta)
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: _copy(d), metadata=meta)
    return field(default=default, metadata=meta)


def _copy(d):
    import copy
    return copy.deepcopy(d)


# ----------------------------------------------------------------------------- the schema
@dataclass
class Box:
    lower: tuple = key(kind="vector", unit="m", doc="lower corner (x, y[, z])")
    upper: tuple = key(kind="vector", unit="m", doc="upper corner (x, y[, z])")

    def contains(self, other: "Box", tol: float = 0.0) -> bool:
        return all(lo - tol <= olo and ohi <= hi + tol for lo, hi, olo, ohi in
                   zip(self.lower, self.upper, other.lower, other.upper))


@dataclass
class FluidBlock(Box):
    surface_amplitude: float = key(0.0, kind="float", unit="m",
                                   doc="top surface y = upper + a cos(pi x'/L) across the block "
                                       "(x' from its lower x, L its length): the first sloshing "
                                       "mode, for free-oscillation tests; 0 = flat")


@dataclass
class Container(Box):
    open_top: bool = key(True, kind="bool", doc="no wall on the top face (the usual tank)")


@dataclass
class Material:
    density: float = key(1000.0, kind="float", unit="kg/m^3", positive=True,
                         doc="fluid density rho")
    viscosity: float = key(1.0e-3, kind="float", unit="Pa s", nonneg=True,
                           doc="dynamic viscosity mu (0 drops the viscous terms)")


@dataclass
class Discretisation:
    dx: float = key(kind="float", unit="m", positive=True,
                    doc="initial particle spacing (fluid lattice and wall particles)")
    support_ratio: float = key(3.0, kind="float", positive=True,
                               doc="MLS support radius h0 = support_ratio * dx")
    weight: str = key("gaussian", kind="str", choices=("gaussian", "spline4", "bump"),
                      doc="MLS weight: gaussian exp(-6.25 q^2), spline4 (Eq. 17), "
                          "bump (Eq. 16 with q = d/h0)")
    derivatives: str = key("diffuse", kind="str", choices=("diffuse", "full"),
                           doc="diffuse: derivatives of the fitted polynomial at the centre; "
                               "full: MLS derivatives of Eqs. 22-27")
    dummy_layers: int = key(0, kind="int", nonneg=True,
                            doc="layers of dummy particles behind each wall (count in the "
                                "kernel sum only); 0 = enough to reach depth h0")
    wall_basis: str = key("quadratic", kind="str", choices=("quadratic", "linear"),
                          doc="MLS basis at wall particles (their rows need first derivatives)")
    quadratic_margin: float = key(2.0, kind="float", minimum=1.0,
                                  doc="a quadratic fit needs this many times as many points as "
                                      "basis terms; fewer: linear fit (fluid: free surface)")
    wall_pressure: str = key("extrapolated", kind="str", choices=("neumann", "extrapolated"),
                             doc="wall rows: neumann (Eq. 9 with MLS n.grad) or extrapolated "
                                 "from the fluid with grad p = rho (f - a) (Adami et al. 2012)")
    wall_slip: bool = key(True, kind="bool",
                          doc="wall particles carry the tangential velocity of the fluid next "
                              "to them in div u~ and in the viscous term (free slip, Eq. 8); "
                              "false: the wall's own (no slip)")
    merge: float = key(0.5, kind="float", minimum=0.0, maximum=0.9,
                       doc="fluid points closer than this fraction of dx after the advection "
                           "are merged into one at their midpoint (mean velocity and "
                           "pressure): FPM's points carry no mass, and a pair this close "
                           "makes every fit around it ill-posed; 0 = never")
    pivot_tolerance: float = key(0.0, kind="float", minimum=0.0, maximum=0.5,
                                 doc="a Cholesky pivot below this fraction of its diagonal "
                                     "makes the fit fall back (0 = 1e-6 in f64, 1e-4 in f32)")
    wall_guard: float = key(0.5, kind="float", positive=True, maximum=1.0,
                            doc="penetration guard: fluid is kept this fraction of dx from walls "
                                "(0.5: no closer than the initial lattice's first row)")
    max_neighbours: int = key(0, kind="int", nonneg=True,
                              doc="neighbour-list capacity per particle; 0 = estimated from "
                                  "the support ratio")


@dataclass
class FreeSurface:
    beta: float = key(0.97, kind="float", minimum=0.5, maximum=1.0,
                      doc="kernel-sum threshold of Eq. 29: surface if n_i < beta n0")
    asymmetry: float = key(0.07, kind="float", nonneg=True,
                           doc="and |sum w (r_j - r_i)| / (h0 sum w) above this "
                               "(0 disables the asymmetry test)")
    sparse: float = key(0.80, kind="float", minimum=0.0, maximum=1.0,
                        doc="surface regardless of asymmetry if n_i < sparse n0 "
                            "(thin sheets, drops)")
    cone_angle: float = key(45.0, kind="float", minimum=0.0, maximum=89.0, unit="deg",
                            doc="fluid is also surface if the cone of this half-angle pointing "
                                "away from its neighbours' centroid holds no neighbour within "
                                "h0 (films on walls, whose kernel sum the wall fills); 0 = off")


@dataclass
class Shifting:
    enabled: bool = key(True, kind="bool", doc="particle shifting (Xu et al. 2009)")
    coefficient: float = key(0.04, kind="float", nonneg=True,
                             doc="C in dr = C U_max dt sum_j (rbar/r_ij)^2 e_ij")
    limit: float = key(0.1, kind="float", positive=True,
                       doc="largest shift per step, as a fraction of dx")
    velocity_filter: float = key(0.1, kind="float", minimum=0.0, maximum=1.0,
                                 doc="XSPH-type velocity filter eps (0 = off)")


@dataclass
class Time:
    end: float = key(1.0, kind="float", unit="s", positive=True, doc="simulated end time")
    cfl: float = key(0.12, kind="float", positive=True, doc="factor of Eq. 30, dt <= cfl h0/U")
    force_factor: float = key(0.24, kind="float", positive=True,
                              doc="factor of Eq. 31, dt <= force_factor sqrt(h0/|f|)")
    cfl_ballistic: float = key(0.5, kind="float", nonneg=True, maximum=1.0,
                               doc="a ballistic particle (no stencil: it flies under gravity "
                                   "alone) limits dt by moving at most this fraction of its "
                                   "clearance (to the nearest fluid or wall particle, less "
                                   "dx/2) a step, never less than cfl h0, instead of Eq. 30; "
                                   "0 = Eq. 30 for it too")
    dt_max: float = key(1.0e-3, kind="float", unit="s", positive=True, doc="largest time step")
    dt_min: float = key(1.0e-7, kind="float", unit="s", positive=True,
                        doc="a step below this stops the run as diverged")


@dataclass
class Solver:
    tolerance: float = key(1.0e-5, kind="float", positive=True,
                           doc="BiCGSTAB stop: relative residual of the row-scaled system")
    max_iterations: int = key(1000, kind="int", positive=True, doc="BiCGSTAB iteration cap")
    preconditioner: str = key("multigrid", kind="str", choices=("multigrid", "jacobi"),
                              doc="BiCGSTAB's preconditioner: multigrid = a V-cycle on the cell "
                                  "grid (iterations nearly independent of dx); jacobi = the row "
                                  "scaling alone (docs/method.md §1.7)")
    retries: int = key(3, kind="int", nonneg=True,
                       doc="a step whose pressure solve does not converge is redone with half "
                           "the dt, at most this many times; then the run stops")
    max_speed: float = key(None, kind="float", nonneg=True, unit="m/s",
                           doc="fluid faster than this leaves the flow (kind escaped, frozen, "
                               "logged and counted), so that one kicked particle does not set "
                               "the dt of the whole run; default 10 (sqrt(2 g H) + the walls' "
                               "top speed), H the container height; 0 = never")
    max_too_fast: float = key(0.002, kind="float", nonneg=True, maximum=1.0,
                              doc="more of the fluid than this fraction removed by max_speed "
                                  "over the run is a divergence: the run stops (kicks that "
                                  "repeat are a failing solution, not spray)")


@dataclass
class Motion:
    moves: str = key(kind="str", doc="what moves: 'tank' (the container with every obstacle) or "
                                     "'obstacle N' (N counts from 0 in the obstacles list)")
    type: str = key(kind="str", choices=("piston_solitary", "sway", "roll", "table"),
                    doc="piston_solitary: Goring's solitary-wave paddle (Eqs. 32-36); sway: "
                        "A(t) sin(2 pi t/T + phase) with A ramped up linearly; roll: an angle "
                        "A(t) sin(2 pi t/T + phase) about a pivot; table: a displacement or "
                        "angle time series from a CSV file")
    axis: int = key(0, kind="int", nonneg=True,
                    doc="piston_solitary, sway, table of displacements: direction of the "
                        "motion (0 = x)")
    height_ratio: float = key(None, kind="float", positive=True,
                              doc="piston_solitary: wave height over depth, H/d")
    depth: float = key(None, kind="float", positive=True, unit="m",
                       doc="piston_solitary: still-water depth d")
    amplitude: float = key(None, kind="float", unit="m", doc="sway: amplitude A_max")
    amplitude_deg: float = key(None, kind="float", unit="deg",
                               doc="roll: angle amplitude (2D: counter-clockwise positive)")
    period: float = key(None, kind="float", positive=True, unit="s",
                        doc="sway, roll: period T")
    phase: float = key(0.0, kind="float", unit="rad",
                       doc="sway, roll: phase (a motion must start at its reference "
                           "position, so a phase needs ramp_periods > 0)")
    ramp_periods: float = key(2.0, kind="float", nonneg=True,
                              doc="sway, roll: periods over which the amplitude ramps up from 0")
    pivot: tuple = key(None, kind="vector", unit="m",
                       doc="roll, table of angles: the point the body turns about (it moves "
                           "with any translation of the same body)")
    rotation_axis: tuple = key(None, kind="vector",
                               doc="roll, table of angles, 3D only: the axis turned about "
                                   "(right-hand rule); default -y, so that a positive angle "
                                   "lifts +x as in 2D")
    kind: str = key("displacement", kind="str", choices=("displacement", "angle"),
                    doc="table: what the value column holds (an angle in degrees needs pivot)")
    start: float = key(0.0, kind="float", nonneg=True, unit="s",
                       doc="piston_solitary: time the paddle starts")
    file: str = key(None, kind="str", doc="table: CSV file (columns t, value; a header row), "
                                          "relative to the scene file")


@dataclass
class Camera:
    position: tuple = key(None, kind="vector", unit="m",
                          doc="3D scenes: where the camera is; default: in front of the tank, to "
                              "the right and above, far enough to frame it")
    target: tuple = key(None, kind="vector", unit="m",
                        doc="3D scenes: the point looked at; default: the container centre")
    fov: float = key(35.0, kind="float", unit="deg", positive=True, maximum=170.0,
                     doc="vertical field of view")


@dataclass
class Output:
    fps: float = key(30.0, kind="float", positive=True, unit="1/s",
                     doc="frames per simulated second (video and probes)")
    probe_fps: float = key(300.0, kind="float", positive=True, unit="1/s",
                           doc="probe rows per simulated second (at least fps)")
    colour_by: str = key("speed", kind="str", choices=("speed", "pressure"),
                         doc="field that colours particles in frames")
    stills: list = key([], kind="list", item="float", unit="s",
                       doc="simulated times at which PNG stills are written")
    video: bool = key(True, kind="bool", doc="write an MP4 of the run")
    resolution: tuple = key((1280, 720), kind="vector", item="int", unit="px",
                            doc="frame size (width, height)")
    camera: Camera = key(Camera, kind="section", doc="the view of 3D frames (2D ignores it)")
    gauges: list = key([], kind="list", item="float", unit="m",
                       doc="wave gauges at these x (in the tank's frame): free-surface elevation "
                           "of the connected water above the floor, probe columns gauge_<x>")
    runup: bool = key(False, kind="bool",
                      doc="run-up probe: the highest point of the connected water at the +x "
                          "wall, above the floor (probe column runup)")
    pressure_points: list = key([], kind="list", item="vector", unit="m",
                                doc="points (in the tank's frame) where the pressure is probed "
                                    "by an MLS fit, after every step: probe columns p_k (at the "
                                    "row's instant), p_k_mean (the dt-weighted mean over the "
                                    "row's interval) and p_k_max (the largest step's value), "
                                    "k = 0, 1, ...; NaN where the point is dry or lies beyond "
                                    "the water (no fit there that does not extrapolate, "
                                    "docs/method.md 7.6)")
    fields: list = key([], kind="list", item="str", choices=("vtk", "npz"),
                       doc="per-frame particle data written every 1/fps: vtk (a .vtu per frame "
                           "and a .pvd index for ParaView), npz (compressed numpy)")
    checkpoint_interval: float = key(0.1, kind="float", nonneg=True, unit="s",
                                     doc="simulated time between checkpoints (the full state, "
                                         "for --resume, and where a sweep's run continues "
                                         "after its worker died); 0: only at the end and on "
                                         "Ctrl-C")


@dataclass
class Scene:
    name: str = key(kind="str", doc="run name; the run folder is renders/<name>")
    dimension: int = key(kind="int", choices=(2, 3), doc="2 or 3")
    container: Container = key(kind="section", doc="the tank: an axis-aligned box")
    fluid_blocks: list = key(kind="list", item=FluidBlock,
                             doc="boxes filled with fluid on a lattice")
    discretisation: Discretisation = key(kind="section", doc="particles and stencils")
    gravity: tuple = key(None, kind="vector", unit="m/s^2",
                         doc="body force f; default (0, -9.81) in 2D, (0, 0, -9.81) in 3D")
    material: Material = key(Material, kind="section", doc="fluid properties")
    obstacles: list = key([], kind="list", item=Box, doc="solid boxes inside the tank")
    motions: list = key([], kind="list", item=Motion,
                        doc="prescribed rigid motions of the tank or of obstacles (paper §3.2-3.3)")
    free_surface: FreeSurface = key(FreeSurface, kind="section", doc="free-surface detection")
    shifting: Shifting = key(Shifting, kind="section",
                             doc="particle shifting (docs/method.md §1.10, §5.1)")
    time: Time = key(Time, kind="section", doc="time stepping")
    solver: Solver = key(Solver, kind="section", doc="pressure solve")
    output: Output = key(Output, kind="section", doc="what a run writes")
    precision: str = key("f64", kind="str", choices=("f32", "f64"), doc="floating-point precision")

    source: str = field(default="<scene>", metadata=dict(kind="internal"))

    @property
    def h0(self) -> float:
        return self.discretisation.support_ratio * self.discretisation.dx


def section_class(owner, name):
    """The dataclass of the section ``name`` (sections are typed by name, not by annotation)."""
    return {"container": Container, "discretisation": Discretisation, "material": Material,
            "free_surface": FreeSurface, "shifting": Shifting, "time": Time, "solver": Solver,
            "output": Output, "camera": Camera}[name]


def join(path, name):
    return f"{path}.{name}" if path else name
