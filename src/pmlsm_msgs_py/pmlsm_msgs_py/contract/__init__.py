"""Layer 2 of the contract package, the contract proper: topic names and QoS
(:mod:`.topics`), typed views of the messages in SI units (:mod:`.views`, with the field checks
they share, :mod:`.fields`), and their wire
form (:mod:`.cdr`, the CDR encoding the in-process bus and the recorder share).

Imports the core (layer 1) and the message types; not the node runtime or recording."""
