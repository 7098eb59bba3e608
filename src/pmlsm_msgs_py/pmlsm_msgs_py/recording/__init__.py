"""Layer 4 of the contract package, recording: the rosbag2 MCAP writer (:mod:`.bag`), the
message types and QoS a recording names (:mod:`.types`), the in-process tap (:mod:`.tap`) and the
writer process behind it (:mod:`.writer_process`), and the recorder node (:mod:`.recorder`).

Imports layers 1-3."""
