"""Results: run folders, the acceptance bounds, a run judged against them, run checks.

* :mod:`~mobman_pin.results.rundir`: :func:`write_run`, :func:`load` -> :class:`RunResult`;
* :mod:`~mobman_pin.results.bounds`: acceptance bounds (``[bounds]``, ``[targets]`` tables,
  each default with its reason) and the regression values the tests hold;
* :mod:`~mobman_pin.results.current`: the current error against the reference being followed,
  and the hold's lag apart;
* :mod:`~mobman_pin.results.targets`: a run against its bounds;
* :mod:`~mobman_pin.results.checks`: a run's size and output folder before it starts, its joint
  limits and drift after it ends.
"""

from mobman_pin.results.rundir import RunResult, load, package_versions, to_jsonable, write_run

__all__ = ["RunResult", "load", "package_versions", "to_jsonable", "write_run"]
