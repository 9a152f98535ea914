"""The simulation loop, on either engine.

* :mod:`~mobman_pin.sim.loop`: :func:`simulate`, the readable Python engine;
* :mod:`~mobman_pin.sim.compiled`: the bridge to the compiled engine ``mobman_pin._core``
  (:mod:`~mobman_pin.sim._engine` loads it and checks its Pinocchio version);
* :mod:`~mobman_pin.sim.faults`: numerical failures as divergences, Ctrl-C;
* :mod:`~mobman_pin.sim.progress`: the progress bar of long runs.
"""
