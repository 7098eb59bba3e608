"""The few rcl and rcutils C structures this package hands to librcl through ctypes (Jazzy's
layouts), for :class:`pmlsm_msgs_py.runtime.outside_sender.RclWriter`,
:class:`pmlsm_msgs_py.runtime.writers.RclTaker` and
:class:`pmlsm_msgs_py.runtime.writer_services.CheckedService`."""
from __future__ import annotations

import ctypes

__all__ = ['RcutilsAllocator', 'RequestId', 'SerializedMessage', 'ServiceInfo', 'TakeBuffer', 'c_function']


class RcutilsAllocator(ctypes.Structure):       # rcutils_allocator_t
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p), ('reallocate', ctypes.c_void_p),
                ('zero_allocate', ctypes.c_void_p), ('state', ctypes.c_void_p)]


class SerializedMessage(ctypes.Structure):      # rcl_serialized_message_t (rcutils_uint8_array_t), from bytes
    _fields_ = [('buffer', ctypes.c_char_p), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', RcutilsAllocator)]


class TakeBuffer(ctypes.Structure):             # the same, its buffer rcutils's memory (not a bytes object)
    _fields_ = [('buffer', ctypes.c_void_p), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', RcutilsAllocator)]


class RequestId(ctypes.Structure):              # rmw_request_id_t (RMW_GID_STORAGE_SIZE 16 in Jazzy)
    _fields_ = [('writer_guid', ctypes.c_int8 * 16), ('sequence_number', ctypes.c_int64)]


class ServiceInfo(ctypes.Structure):            # rmw_service_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('request_id', RequestId)]


def c_function(soname: str, name: str, argtypes: list, restype: object) -> ctypes._CFuncPtr:  # contract: ctypes's type
    """``name`` of the library ``soname`` (the copy rclpy has loaded, found by its soname),
    typed: ``argtypes``, ``restype``."""
    function = getattr(ctypes.CDLL(soname), name)
    function.argtypes, function.restype = argtypes, restype
    return function
