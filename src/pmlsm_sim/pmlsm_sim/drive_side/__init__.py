"""The drive side of the graph: its node (:mod:`.node`) over any drives that offer
:class:`.interface.Drives`. The sim node (:mod:`pmlsm_sim.sim_node`) is its simulated cabinet."""
