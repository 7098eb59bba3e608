"""Layer 5 of the contract package, its command line: ``pmlsm topic`` (:mod:`.topic`).

Imports any layer before it."""
