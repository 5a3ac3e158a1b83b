"""taichi-fpm: a meshless Finite Pointset Method solver for incompressible free-surface flow."""

__version__ = "0.1.0"
