"""Layer 3 of the contract package, the node runtime: parameters declared from the
declarations (:mod:`.parameters`), what a node watches (:mod:`.watching`: the first sample's
gate, the writer check), spinning (:mod:`.spinning`) and a node process from start to end
(:mod:`.main`), the lifecycle start (:mod:`.lifecycle`), the writers' identity
(:mod:`.writers`, :mod:`.writer_services`), the in-process bus (:mod:`.intra`, with
its writer to readers outside the process, :mod:`.outside_sender`), domains
(:mod:`.domains`, :mod:`.domain_probe`), real time (:mod:`.realtime`, the composed graph's
loop; :mod:`.scheduling`, the control thread as a real-time task; :mod:`.logrelay`, log lines
off the loop) and timing (:mod:`.callback_timing`).

Imports the core and the contract (layers 1-2) and rclpy; not recording (a process that
records hands the recorder in)."""
