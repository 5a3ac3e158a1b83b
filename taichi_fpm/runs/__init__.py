"""Runs: a scene run to its end into a run folder (:mod:`.runner`) with its outputs
(:mod:`.outputs`: probes, frames, videos, per-frame fields), probes (:mod:`.probes`,
:mod:`.probe_log`), VTK files, metadata, progress, and reading a run folder back
(:mod:`.folder`)."""
