"""Studies: robots x solver settings x target sets x modes x seeds, run as cells on Dask (``dhkit sweep``).

``study.py`` turns a study file into cells; ``runner.py`` runs the cells on :mod:`dhkit.parallel` (the one
way dhkit runs work in parallel, Dask distributed, also used by ``grid-report --jobs`` and ``bench --jobs``),
writes each one's results as it finishes and resumes; ``report.py`` summarises a results file.
"""
