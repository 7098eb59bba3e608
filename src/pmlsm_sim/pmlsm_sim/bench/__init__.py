"""The simulated bench: scenarios, the in-process engine, plots and the ``pmlsm`` command."""
