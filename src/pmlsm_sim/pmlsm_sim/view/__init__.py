"""Watching a running graph live in Foxglove (``pmlsm view``, ``pmlsm launch --view``).

* :mod:`.bridge`: the WebSocket server (foxglove-sdk), one CDR channel per graph topic with
  its ``ros2msg`` schema, and the derived channels;
* :mod:`.derived`: what the derived channels carry (e_i against the plain reference, E_i,
  the coupling gain, the estimates beside the nominal values);
* :mod:`.params`: the nodes' live gains as Foxglove parameters, set through the nodes' own
  parameter services (the validation ``ros2 param set`` gets);
* :mod:`.sink`: the composed graph's in-process tap and the viewer process behind it;
* :mod:`.outside`: ``pmlsm view``, a process of its own that subscribes through DDS.
"""
