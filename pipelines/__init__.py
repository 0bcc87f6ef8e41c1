"""Thesis test pipelines (Ahlman 2020, §3.1, §4.1, A.4): run a DEM test, coarse-grain every
frame with :mod:`cg`, compare with references computed from the engine's wall log, and write
figures, ``metrics.json`` and ``report.md`` under ``results/<test>/``.

Entry point: ``python -m pipelines.run <test> --size small|full`` (see :mod:`pipelines.run`).
"""
