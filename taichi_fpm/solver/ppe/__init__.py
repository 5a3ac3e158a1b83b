"""The pressure Poisson equation (Eq. 7, Eq. 9 at walls): row types, right sides and
coefficients (:mod:`.rows`), and the BiCGSTAB solve over them (:mod:`.bicgstab`)."""
from .bicgstab import BiCGSTAB, SolveResult
from .rows import PressureRows

__all__ = ["BiCGSTAB", "PressureRows", "SolveResult"]
