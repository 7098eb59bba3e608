"""The bench as a library: scenarios (:mod:`.scenario`, :mod:`.schema`, :mod:`.yamlfile`), the
in-process engine (:mod:`.engine`, :mod:`.engine_kernel`), the nodes' parameters from a
scenario (:mod:`.params`), a run's results and metrics (:mod:`.results`), reports of recorded
runs (:mod:`.report`), plots (:mod:`.plots`), output directories (:mod:`.outdir`).

No command line and no ROS here (``tests/unit/test_layers.py``): the commands that use it are
in :mod:`pmlsm_sim.commands`, the fault suite in :mod:`pmlsm_sim.faults`."""
