"""Layer 1 of the contract package, the pure core: the field declarations (:mod:`.spec`), the
graph's parameters and time-outs (:mod:`.graph_params`, :mod:`.supervision`), the sample
protocol's acceptance rules (:mod:`.protocol`), the quick stop (:mod:`.quickstop`), the one
base of the project's errors (:mod:`.errors`), and the process settings every entry point
makes before numpy and rclpy start (:mod:`.blas`, :mod:`.dds_profiles`).

Standard library and numpy only: no rclpy, no message type. The engine, the scenario and the
plant use this layer and no other (``tests/unit/test_layers.py``)."""
