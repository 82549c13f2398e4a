"""Co-simulation with Eclipse SUMO: the ``sumo`` backend (``make_env(..., backend="sumo")``).

SUMO drives the HDVs with its own car-following (IDM by default) and lane-change models; our
truth model drives the CAVs, exactly as in the built-in backend, and writes their states into
SUMO each control tick so that SUMO's HDVs react to them. Collisions are found by our own
separating-axis checker on the true states at every physics substep; SUMO's collision handling is
switched off and a vehicle that leaves SUMO raises :class:`~safe_rmm.sumo.bridge.SumoVehicleLost`.

Modules, one concept each:

* :mod:`~safe_rmm.sumo.config` -- ``SumoConfig``, the ``sumo`` section of the run config;
* :mod:`~safe_rmm.sumo.coords` -- SUMO front-bumper / compass poses <-> our centre / radian poses;
* :mod:`~safe_rmm.sumo.network` -- plain-XML network from our road, ``netconvert``, cache;
* :mod:`~safe_rmm.sumo.drivers` -- HDV vehicle types and the scripted threats in SUMO terms;
* :mod:`~safe_rmm.sumo.bridge` -- the libsumo session: start, insert, move, step, read, checks;
* :mod:`~safe_rmm.sumo.physics` -- numba kernels: CAV truth path, HDV interpolation, collisions;
* :mod:`~safe_rmm.sumo.backend` -- ``SumoWorld``, the :class:`~safe_rmm.sim.world.World` on SUMO.

libsumo runs **one simulation per process**: every environment of this backend reloads it at
``reset``, so several environments may live in one process as long as they play their episodes
one after the other (as the evaluation cache does); stepping one after another one has reset
raises. Parallel evaluation and training workers are separate processes, each with its own SUMO.

Nothing here imports libsumo at import time except :mod:`~safe_rmm.sumo.bridge`.
"""
