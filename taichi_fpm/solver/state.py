"""The particle state at one time, as numpy arrays: what ``Simulation.state()`` returns and what
a run folder's frames and final state read back as."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

from ..constants import FLUID

ARRAYS = ("x", "v", "p", "kind", "id", "surface", "normal", "anchor", "body")


@dataclass(frozen=True, eq=False)
class State(Mapping):
    """Particle arrays (attributes, or items: ``state.x`` is ``state["x"]``):

    - ``x`` (N, dim) positions, m; ``v`` (N, dim) velocities, m/s; ``p`` (N,) pressures, Pa;
    - ``kind`` (N,): ``constants.FLUID``, ``WALL``, ``DUMMY`` or ``ESCAPED``; ``id`` (N,), the
      particle's number in the initial set;
    - ``surface`` (N,): 1 for free-surface fluid and dry walls;
    - ``normal``, ``anchor``, ``body``: wall normals, the wall particle a dummy backs, the solid
      a wall or dummy belongs to (None where a file does not hold them);

    and the time ``t`` (s) and ``step``.  The solver keeps particles in cell order, which
    changes every step; :meth:`by_id` sorts by ``id``.
    """
    x: np.ndarray
    v: np.ndarray
    p: np.ndarray
    kind: np.ndarray
    id: np.ndarray
    surface: np.ndarray
    normal: np.ndarray = None
    anchor: np.ndarray = None
    body: np.ndarray = None
    t: float = float("nan")
    step: int = -1

    __eq__ = object.__eq__          # arrays do not compare to one truth value
    __hash__ = object.__hash__

    def __getitem__(self, name: str):
        if name not in ARRAYS or getattr(self, name) is None:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self):
        return (k for k in ARRAYS if getattr(self, k) is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    @property
    def fluid(self) -> np.ndarray:
        """Mask of the fluid particles still in the flow."""
        return self.kind == FLUID

    def by_id(self) -> "State":
        order = np.argsort(self.id, kind="stable")
        return replace(self, **{k: self[k][order] for k in self})

    @classmethod
    def from_arrays(cls, arrays: Mapping, t=float("nan"), step=-1) -> "State":
        """From a mapping of arrays (an npz file, ``read_state``); unknown keys are left out."""
        names = {f.name for f in fields(cls)}
        a = {k: np.asarray(arrays[k]) for k in arrays if k in names and k in ARRAYS}
        return cls(t=float(t), step=int(step), **a)
