"""Services that answer only the run's own processes: each request judged by its caller.

The resets (``/pmlsm/sim/reset_faults``, each axis's ``reset_faults`` and ``rearm_coupling``,
the identifier's and the coordinator's) clear latched faults and end holds: a process that
is not the run's must not reach them. Like a message (:mod:`pmlsm_msgs_py.runtime.writers`), a
request carries its writer's gid: ``rmw_service_info_t.request_id.writer_guid``, whose first
:data:`~pmlsm_msgs_py.runtime.writers.GUID_PREFIX_BYTES` bytes name the caller's DDS participant.
rclpy 7.1 (Jazzy) hands a service callback the sequence number only, so a
:class:`CheckedService` takes its requests itself (``rcl_take_request_with_info`` through
ctypes) and answers through ``rcl_send_response`` with the response converted by the
message type's own C functions (its ``_CONVERT_FROM_PY`` capsule):

* a request of a participant announced under the run's key is answered by the callback;
* any other waits :data:`~pmlsm_msgs_py.runtime.writers.UNANNOUNCED_WAIT_S` (and up to
  :data:`SWEEP_S` more) for its caller's announcement (a tool of the run that has just
  joined), then is answered ``success: false`` with :data:`REFUSED` and counted in the
  node's ``refused_from_outside`` (beyond :data:`WAITING_AT_MOST` waiting, at once).

The run's own tools join with the key the launcher leaves for its user
(:func:`pmlsm_msgs_py.runtime.domains.read_run_key`, :func:`join_with_run_key`): ``pmlsm reset`` and
the fault suite's probes. A ``ros2 service call`` from a shell is refused with that reason.
A node without the key (started by hand, or ``--trust-outside-writers``) answers every
caller, as before (:func:`create_run_service`). The nodes of a composed process judge their
callers too since 2026-12-25 (an idle judged service costs the executor nothing measurable:
doc/known-gaps.md has the figures).
A service of another shape is judged with a ``refuse`` of its own (how its response says
no; :func:`refuse_trigger` is the default, for std_srvs/Trigger, and the lifecycle's
``change_state`` says it with ``success: false`` and a log line,
:mod:`pmlsm_msgs_py.runtime.lifecycle`), and may be one whose rcl service exists already (``handle``:
the lifecycle state machine's own).
"""
from __future__ import annotations

import ctypes
import functools
import time
import weakref
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy   # rclpy's binding (its Service)
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_services_default
from rclpy.type_support import check_is_valid_srv_type
from rclpy.waitable import NumberOfEntities, Waitable

from pmlsm_msgs_py.runtime import writers
from pmlsm_msgs_py.runtime.domains import read_run_key
from pmlsm_msgs_py.runtime.rcl_c import RequestId, ServiceInfo, c_function

__all__ = ['REFUSED', 'CheckedService', 'create_run_service', 'join_with_run_key', 'refuse_trigger']

#: The start of the answer to a caller that is not one of the run's processes.
REFUSED = "refused: the caller is not one of the run's processes"
#: Requests taken at most per wake (the rest keep the service ready).
TAKE_AT_MOST = 16
#: How often waiting requests are looked at while some wait, s.
SWEEP_S = 0.25
#: Requests that wait for an announcement at most; more are refused at once.
WAITING_AT_MOST = 64


class _MessageC:
    """The C functions of one message type (its rosidl capsules): create, destroy, from Python."""

    def __init__(self, msg_type: type) -> None:
        # The capsules rosidl_generator_py puts on every message class (private names of
        # rosidl's, the only handle on the type's C functions from Python).
        meta = type(msg_type)
        if getattr(meta, '_CREATE_ROS_MESSAGE', None) is None:      # contract: rosidl's capsule
            meta.__import_type_support__()
        get = ctypes.pythonapi.PyCapsule_GetPointer
        get.restype, get.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
        # PYFUNCTYPE: called with the GIL held (the conversion uses the Python C API).
        create = meta._CREATE_ROS_MESSAGE           # contract: rosidl's capsule
        destroy = meta._DESTROY_ROS_MESSAGE         # contract: rosidl's capsule
        from_py = meta._CONVERT_FROM_PY             # contract: rosidl's capsule
        to_py = meta._CONVERT_TO_PY                 # contract: rosidl's capsule
        self.create = ctypes.PYFUNCTYPE(ctypes.c_void_p)(get(create, None))
        self.destroy = ctypes.PYFUNCTYPE(None, ctypes.c_void_p)(get(destroy, None))
        self.from_py = ctypes.PYFUNCTYPE(ctypes.c_bool, ctypes.py_object, ctypes.c_void_p)(get(from_py, None))
        self.to_py = ctypes.PYFUNCTYPE(ctypes.py_object, ctypes.c_void_p)(get(to_py, None))


class _RclServices:
    """``rcl_take_request_with_info`` and ``rcl_send_response`` in the librcl rclpy has loaded."""

    def __init__(self) -> None:
        self.take = c_function('librcl.so', 'rcl_take_request_with_info',
                               [ctypes.c_void_p, ctypes.POINTER(ServiceInfo), ctypes.c_void_p], ctypes.c_int)
        self.send = c_function('librcl.so', 'rcl_send_response',
                               [ctypes.c_void_p, ctypes.POINTER(RequestId), ctypes.c_void_p], ctypes.c_int)
        self.reset_error = c_function('librcutils.so', 'rcutils_reset_error', [], None)


_rcl = functools.cache(_RclServices)       # one per process, made on first use


def _check_shape(srv_type: type) -> None:
    fields = srv_type.Response.get_fields_and_field_types()
    if srv_type.Request.get_fields_and_field_types() or fields.get('success') != 'boolean' or \
            fields.get('message') != 'string':
        # builtin: a service type the code passes that this wrapper does not take
        raise TypeError(f'{srv_type.__name__}: a judged service needs a request without fields and a response '
                        'with success and message (std_srvs/Trigger), or a refuse of its own')


def refuse_trigger(response: Any, reason: str) -> Any:
    """A std_srvs/Trigger response that says no, and why."""
    response.success, response.message = False, reason
    return response


class CheckedService(Waitable):
    """A service that answers only the run's processes (see the module docstring); the
    others are answered :data:`REFUSED` and counted (:attr:`refused`, :attr:`refused_writers`)."""

    def __init__(self, node: Node, srv_type: type, name: str, callback: Callable[[Any, Any], Any],
                 judge: writers.RunWriters, qos: QoSProfile = qos_profile_services_default, *,
                 refuse: Callable[[Any, str], Any] | None = None, handle: Any = None) -> None:
        """``refuse(response, reason)``: the response that says no (default
        :func:`refuse_trigger`, for Trigger-shaped services only); ``handle``: an
        ``_rclpy.Service`` that exists already (named ``name``), which this takes the
        requests of and leaves to its owner at :meth:`destroy`."""
        super().__init__(node.default_callback_group)
        if refuse is None:
            _check_shape(srv_type)
        check_is_valid_srv_type(srv_type)            # loads its type support, as node.create_service does
        self.srv_type, self.callback, self.judge = srv_type, callback, judge
        self._say_no = refuse or refuse_trigger
        self.topic = node.resolve_service_name(name)
        self._owns_handle = handle is None
        if handle is None:
            with node.handle:
                handle = _rclpy.Service(node.handle, srv_type, self.topic, qos.get_c_qos_profile())
        self.handle = handle
        self._rcl = _rcl()
        self._request_c, self._response_c = _MessageC(srv_type.Request), _MessageC(srv_type.Response)
        self._request = self._request_c.create()     # taken into (read where the request has fields)
        if not self._request:
            raise MemoryError(f'{self.topic}: could not create a request')
        self._fields = bool(srv_type.Request.get_fields_and_field_types())
        self._info = ServiceInfo()
        self._index: int | None = None
        # (taken at, id, caller gid, request)
        self.waiting: deque[tuple[float, RequestId, bytes, Any]] = deque()
        self.answered = 0
        self.refused = 0
        self.refused_writers: set[bytes] = set()
        self._node = weakref.ref(node)
        # Wall time, whatever the node's clock (a lockstep node's ROS time follows /clock).
        self._sweeper = node.create_timer(SWEEP_S, self._sweep, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._sweeper.cancel()                       # runs only while some request waits
        judge.on_admitted(self.release_waiting)
        node.add_waitable(self)

    # -- the Waitable interface (what an executor calls) ---------------------------------------

    def __enter__(self) -> None:          # the handle is in use while an executor waits on it
        self.handle.__enter__()

    def __exit__(self, *exc: object) -> None:
        self.handle.__exit__(*exc)

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_services=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        self._index = wait_set.add_service(self.handle)

    def is_ready(self, wait_set: Any) -> bool:
        return self._index is not None and wait_set.is_ready('service', self._index)

    def take_data(self) -> list[tuple[RequestId, bytes, Any]]:
        out: list[tuple[RequestId, bytes, Any]] = []
        with self.handle:
            while len(out) < TAKE_AT_MOST:
                if self._rcl.take(self.handle.pointer, ctypes.byref(self._info), self._request) != 0:
                    self._rcl.reset_error()          # nothing left (RCL_RET_SERVICE_TAKE_FAILED) or an error
                    break
                request_id = RequestId.from_buffer_copy(self._info.request_id)
                request = self._request_c.to_py(self._request) if self._fields else self.srv_type.Request()
                out.append((request_id, bytes(request_id.writer_guid), request))
        return out

    async def execute(self, taken_data: list[tuple[RequestId, bytes, Any]] | None) -> None:
        now = time.monotonic()
        for request_id, gid, request in taken_data or ():
            if self.judge.admits(gid):
                self._answer(request_id, request)
            elif len(self.waiting) >= WAITING_AT_MOST:
                self._refuse(request_id, gid)
            else:
                self.waiting.append((now, request_id, gid, request))
        self._sweep()

    # -- the rest ----------------------------------------------------------------------------------

    def _answer(self, request_id: RequestId, request: Any) -> None:
        """The callback's answer; one that raised is answered no with the error (every other
        caller is still answered, and the executor goes on)."""
        try:
            response = self.callback(request, self.srv_type.Response())
        except Exception as exc:          # noqa: BLE001 - said to the caller, not raised in the executor
            response = self._say_no(self.srv_type.Response(), f'error: {type(exc).__name__}: {exc}')
        self.answered += 1
        self._send(request_id, response)

    def _refuse(self, request_id: RequestId, gid: bytes) -> None:
        self.refused += 1
        self.refused_writers.add(gid)
        self._send(request_id, self._say_no(
            self.srv_type.Response(),
            f'{REFUSED} (participant {gid[:writers.GUID_PREFIX_BYTES].hex()} was not announced under the '
            "run's key); call it through `pmlsm reset` or `pmlsm lifecycle`, which join the run with the key "
            'the launcher leaves for its user'))

    def _send(self, request_id: RequestId, response: Any) -> None:
        c = self._response_c.create()
        try:
            if not self._response_c.from_py(response, c):
                # builtin: rclpy's conversion of a response of the service's own type failed
                raise TypeError(f'{self.topic}: the response could not be converted')
            with self.handle:
                if self._rcl.send(self.handle.pointer, ctypes.byref(request_id), c) != 0:
                    self._rcl.reset_error()          # the caller has gone: nothing to answer
        finally:
            self._response_c.destroy(c)

    def _sweep(self) -> None:
        """Refuse the requests that waited longer than UNANNOUNCED_WAIT_S; the timer runs while
        some wait."""
        now = time.monotonic()
        while self.waiting and now - self.waiting[0][0] > writers.UNANNOUNCED_WAIT_S:
            _, request_id, gid, _request = self.waiting.popleft()
            self._refuse(request_id, gid)
        if self.waiting and self._sweeper.is_canceled():
            self._sweeper.reset()
        elif not self.waiting and not self._sweeper.is_canceled():
            self._sweeper.cancel()

    def release_waiting(self) -> None:
        """A participant was admitted: its waiting requests are answered, in order."""
        waiting, self.waiting = self.waiting, deque()
        for entry in waiting:             # _answer does not raise (a callback's error is answered)
            if self.judge.admits(entry[2]):
                self._answer(entry[1], entry[3])
            else:
                self.waiting.append(entry)
        self._sweep()

    def refused_so_far(self) -> int:
        """Refused, counting those still waiting for an announcement."""
        return self.refused + len(self.waiting)

    def destroy(self) -> None:
        """Destroy the service, once no executor holds its node any more (as
        :meth:`pmlsm_msgs_py.runtime.writers.CheckedSubscription.destroy`). The C request it takes
        into is left to the process's end (a few bytes): a take still under way elsewhere
        must not write into freed memory."""
        node = self._node()
        if node is not None:
            node.remove_waitable(self)
            node.destroy_timer(self._sweeper)
        self.judge.forget(self.release_waiting)
        if self._owns_handle:
            self.handle.destroy_when_not_in_use()


def create_run_service(node: Node, srv_type: type, name: str, callback: Callable[[Any, Any], Any]) -> Any:
    """A service of ``node`` that answers only the run's processes where the node judges by
    writer (:func:`pmlsm_msgs_py.runtime.writers.join_run`), else a plain rclpy service."""
    judge = writers.run_writers_of(node)
    if judge is None:
        return node.create_service(srv_type, name, callback)
    writers.read_announcements(node)
    service = CheckedService(node, srv_type, name, callback, judge)
    writers.keep_judged(node, service)
    return service


def join_with_run_key(node: Node, domain_id: int) -> bool:
    """Make ``node``'s process one of the run's on ``domain_id`` with the key its launcher
    left (:func:`pmlsm_msgs_py.runtime.domains.read_run_key`), so that the run's judged services
    answer it; whether there was a key to join with."""
    key = read_run_key(domain_id)
    if key is None:
        return False
    try:
        judge = writers.RunWriters(bytes.fromhex(key))
    except ValueError:
        return False
    writers.join_run(node, judge)
    return True
