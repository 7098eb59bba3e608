"""pmlsm_msgs_py."""
