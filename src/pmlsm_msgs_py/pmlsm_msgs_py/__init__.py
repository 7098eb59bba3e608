"""The contract of the PMLSM bench: topic names, QoS profiles, typed views of messages.

Every topic uses a common_interfaces type so any ROS tool can show it; :mod:`.views` says
what each field means, in SI units, and converts to and from the messages.
"""
