"""The ``pmlsm`` commands over the bench library (:mod:`pmlsm_sim.bench`): the command line
(:mod:`.cli`, its grammar :mod:`.parser`, :mod:`.entry`), the graph's launcher (:mod:`.launch`, :mod:`.procs`,
:mod:`.reset`), the functions behind the commands (:mod:`.api`), two hosts (:mod:`.hosts`),
Dask runs (:mod:`.distributed`, :mod:`.sweep`, :mod:`.tune`, :mod:`.accuracy`), the numba
cache at install (:mod:`.precompile`) and the parameter reference (:mod:`.paramdoc`).

The fault suite (:mod:`pmlsm_sim.faults`) builds on these; only :mod:`.cli` imports it, for
``pmlsm faults``."""
