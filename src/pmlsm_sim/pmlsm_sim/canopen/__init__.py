"""CiA 402 drives over CANopen: the drives' object dictionary (:mod:`.objects`), simulated
drives of the project's plant (:mod:`.simulated`), the bridge's drives (:mod:`.bridge`) and
the drive bridge node (:mod:`.bridge_node`, ``ros2 run pmlsm_sim drive_bridge``)."""
