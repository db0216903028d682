"""
A single-threaded rclpy executor with a small cost per wake (issue 11's CPU budget).

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` (7.1) rebuilds its wait set from every
node's entities on each wake, walks every waitable (a node's QoS event handlers: about three
per publisher and subscription) in Python twice, and runs each callback as a
:class:`~rclpy.task.Task` coroutine whose guard-condition triggers wake it once more.
:class:`LeanExecutor` keeps what does not change between wakes:

- the entities of its nodes and one ``rcl`` wait set sized for them, rebuilt only when the
  executor's guard condition fired (rclpy triggers it when a node is added or removed and when
  an entity is created or destroyed) or a handle turned out to be destroyed;
- callbacks run at once in the spinning thread, in rclpy's order (timers, subscriptions, guard
  conditions, clients, services, node by node), without a task or a coroutine;
- QoS event handlers go into the wait set by their handle (one C call each); only a ready one
  runs through the ``Waitable`` interface.

Every handle is held (``with handle``) from before the wait until its callback has run, as rclpy
does, so an entity destroyed meanwhile from another thread is skipped, never used freed.  Tasks
(``create_task``, futures' done callbacks, service clients' futures) still run, each once per
wake while pending.  As rclpy's executor (issue 17 item 9):

- a waitable whose ``execute`` awaits a future not done yet (an action server's goal) goes on
  as a task, resumed when the executor wakes, instead of being driven in a loop;
- a callback that raises does not cost the others that were ready in the same wake: they run,
  then the first exception propagates (a guard condition is not waited on twice);
- while such a task holds a mutually exclusive callback group, the group's other entities are
  neither waited on nor run (rclpy's ``can_execute``); a reentrant group is never held.  One
  thread runs everything else, so no two plain callbacks ever overlap.

Not supported: callbacks that are coroutines (``async def``) of subscriptions, timers and
services (a :class:`TypeError` at the call, naming the callback).  ``spin``, ``spin_once``,
``spin_until_future_complete`` (through either name rclpy's base class uses, 7.1 or >= 7.7) and
``shutdown`` behave as rclpy's.
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Optional

from rclpy.event_handler import EventHandler
from rclpy.executors import ConditionReachedException, Executor, ExternalShutdownException, \
    ShutdownException, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec

InvalidHandle = _rclpy.InvalidHandle


class _Entities:
    """What the executor waits on, gathered once: entities by kind, handles, the wait set."""

    def __init__(self, executor: LeanExecutor) -> None:
        self.nodes = executor.get_nodes()
        self.timers = [t for n in self.nodes for t in n.timers]
        self.subscriptions = [s for n in self.nodes for s in n.subscriptions]
        self.guards = [g for n in self.nodes for g in n.guards]
        self.clients = [c for n in self.nodes for c in n.clients]
        self.services = [s for n in self.nodes for s in n.services]
        waitables = [w for n in self.nodes for w in n.waitables]
        #: QoS event handlers by their handle (added directly), the rest through their API
        self.events = [(w, w._EventHandler__event) for w in waitables
                       if type(w) is EventHandler]
        self.waitables = [w for w in waitables if type(w) is not EventHandler]
        own_guards = [executor._guard, executor._sigint_gc]
        self.guard_handles = [g.handle for g in self.guards + own_guards if g is not None]
        self.handles = ([t.handle for t in self.timers] + [s.handle for s in self.subscriptions]
                        + [c.handle for c in self.clients] + [s.handle for s in self.services]
                        + self.guard_handles + [h for _, h in self.events])
        counts = [len(self.subscriptions), len(self.guard_handles), len(self.timers),
                  len(self.clients), len(self.services), len(self.events)]
        for waitable in self.waitables:
            n = waitable.get_num_entities()
            for i, value in enumerate((n.num_subscriptions, n.num_guard_conditions,
                                       n.num_timers, n.num_clients, n.num_services,
                                       n.num_events)):
                counts[i] += value
        with executor.context.handle:
            self.wait_set = _rclpy.WaitSet(*counts, executor.context.handle)
        self.by_pointer: dict[int, Any] = {}
        for entity in self.timers + self.subscriptions + self.clients + self.services:
            self.by_pointer[entity.handle.pointer] = entity
        self.executor_guard = executor._guard.handle.pointer
        self.node_guards = {g.handle.pointer: g for g in self.guards}


class LeanExecutor(Executor):
    """
    Runs callbacks in the thread that calls :meth:`spin` (module docstring).

    Parameters
    ----------
    context:
        The rclpy context (``None``: the default one).

    """

    def __init__(self, *, context: Optional[Any] = None) -> None:
        super().__init__(context=context)
        self._entities: _Entities | None = None
        #: Callback groups held by a waitable's task (their other entities wait).
        self._held_groups: set[Any] = set()
        #: Wakes and callbacks run since the start (for the benchmarks).
        self.wakes = 0
        self.callbacks = 0

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait for work (at most ``timeout_sec`` [s]; ``None``: for ever) and do it."""
        try:
            self._spin_once_impl(timeout_sec)
        except (ShutdownException, TimeoutException, ConditionReachedException):
            pass

    def spin_once_until_future_complete(self, future: Any,
                                        timeout_sec: Optional[float] = None) -> None:
        """Like :meth:`spin_once`, returning as soon as ``future`` is done."""
        future.add_done_callback(lambda _: self.wake())
        try:
            self._spin_once_impl(timeout_sec, future.done)
        except (ShutdownException, TimeoutException, ConditionReachedException):
            pass

    #: The name rclpy >= 7.7's ``spin_until_future_complete`` calls.
    _spin_once_until_future_complete = spin_once_until_future_complete

    def _spin_once_impl(self, timeout_sec: Any = None,
                        wait_condition: Callable[[], bool] = lambda: False) -> None:
        if self._is_shutdown:
            raise ShutdownException()
        if wait_condition():
            raise ConditionReachedException()
        self._run_tasks()
        if wait_condition():
            raise ConditionReachedException()
        timeout = getattr(timeout_sec, 'timeout', timeout_sec)
        timeout_ns = timeout_sec_to_nsec(timeout)
        for _ in range(3):
            if self._entities is None:
                self._entities = _Entities(self)
            entities = self._entities
            entered = []
            try:
                for handle in entities.handles:
                    handle.__enter__()
                    entered.append(handle)
            except InvalidHandle:
                self._release(entered)
                self._entities = None  # an entity was destroyed: gather them again
                continue
            try:
                self._wait_and_run(entities, timeout_ns)
            finally:
                self._release(entered)
            return

    @staticmethod
    def _release(handles: list[Any]) -> None:
        for handle in handles:
            handle.__exit__(None, None, None)

    def _free(self, entities: list[Any]) -> list[Any]:
        """Return ``entities`` without those of a held callback group (rclpy's can_execute)."""
        if not self._held_groups:
            return entities
        return [x for x in entities
                if x.callback_group not in self._held_groups or x.callback_group.can_execute(x)]

    def _wait_and_run(self, e: _Entities, timeout_ns: int) -> None:
        held = bool(self._held_groups)
        timers, subscriptions = self._free(e.timers), self._free(e.subscriptions)
        clients, services = self._free(e.clients), self._free(e.services)
        waitables = self._free(e.waitables)
        events = e.events if not held else [(w, h) for w, h in e.events if self._free([w])]
        guard_handles = e.guard_handles
        if held:
            free_guards = self._free(list(e.node_guards.values()))
            guard_handles = [g.handle for g in free_guards] + [
                g.handle for g in (self._guard, self._sigint_gc) if g is not None]
        wait_set = e.wait_set
        wait_set.clear_entities()
        for sub in subscriptions:
            wait_set.add_subscription(sub.handle)
        for cli in clients:
            wait_set.add_client(cli.handle)
        for srv in services:
            wait_set.add_service(srv.handle)
        for tmr in timers:
            wait_set.add_timer(tmr.handle)
        for gc in guard_handles:
            wait_set.add_guard_condition(gc)
        event_index = [wait_set.add_event(handle) for _, handle in events]
        for waitable in waitables:
            waitable.add_to_wait_set(wait_set)
        with self._context.handle:
            wait_set.wait(timeout_ns)
        self.wakes += 1
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            raise ExternalShutdownException()
        guards_ready = wait_set.get_ready_entities('guard_condition')
        if e.executor_guard in guards_ready:
            self._entities = None  # nodes or entities changed: gather them at the next wake
        timers_ready = set(wait_set.get_ready_entities('timer'))
        subs_ready = set(wait_set.get_ready_entities('subscription'))
        clients_ready = set(wait_set.get_ready_entities('client'))
        services_ready = set(wait_set.get_ready_entities('service'))
        ready_waitables = [w for w in waitables if w.is_ready(wait_set)]
        ready_events = []
        for (handler, _), index in zip(events, event_index):
            if wait_set.is_ready('event', index):
                handler._event_index = index  # what its add_to_wait_set would have set
                if handler.is_ready(wait_set):
                    ready_events.append(handler)
        # every ready entity runs even when one raises (the first exception comes after):
        # a guard condition's trigger is consumed by the wait and would otherwise be lost
        errors: list[BaseException] = []
        for tmr in timers:
            if tmr.handle.pointer in timers_ready and tmr.handle.is_timer_ready():
                self._run_caught(errors, self._run_timer, tmr)
        for sub in subscriptions:
            if sub.handle.pointer in subs_ready:
                self._run_caught(errors, self._run_subscription, sub)
        for pointer in guards_ready:
            gc = e.node_guards.get(pointer)
            if gc is not None and gc.callback is not None:
                self._run_caught(errors, self._call, gc.callback)
        for cli in clients:
            if cli.handle.pointer in clients_ready:
                self._run_caught(errors, self._run_client, cli)
        for srv in services:
            if srv.handle.pointer in services_ready:
                self._run_caught(errors, self._run_service, srv)
        for waitable in ready_waitables + ready_events:
            self._run_caught(errors, self._run_waitable, waitable)
        if errors:
            raise errors[0]

    @staticmethod
    def _run_caught(errors: list[BaseException], run: Callable[..., Any], *args: Any) -> None:
        """Run ``run(*args)``; an exception is kept in ``errors`` (raised after the others)."""
        try:
            run(*args)
        except Exception as err:  # noqa: B902 - re-raised by the caller once all have run
            errors.append(err)

    # -- running one entity (rclpy's _take_* and _execute, without the task) ---------------------

    def _call(self, callback: Callable[..., Any], *args: Any) -> Any:
        result = callback(*args)
        self.callbacks += 1
        if inspect.isawaitable(result):
            if inspect.iscoroutine(result):
                result.close()
            raise TypeError(f'{callback!r} is a coroutine: LeanExecutor runs plain callbacks')
        return result

    def _run_timer(self, tmr: Any) -> None:
        try:
            tmr.handle.call_timer()
        except InvalidHandle:
            return
        self._call(tmr.callback)

    def _run_subscription(self, sub: Any) -> None:
        try:
            msg_info = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:
            return
        if msg_info is None:
            return
        if sub._callback_type is Subscription.CallbackType.MessageOnly:
            self._call(sub.callback, msg_info[0])
        else:
            self._call(sub.callback, *msg_info)

    def _run_service(self, srv: Any) -> None:
        try:
            request, header = srv.handle.service_take_request(srv.srv_type.Request)
        except InvalidHandle:
            return
        if header is None:
            return
        response = self._call(srv.callback, request, srv.srv_type.Response())
        srv.send_response(response, header)

    def _run_client(self, cli: Any) -> None:
        try:
            header, response = cli.handle.take_response(cli.srv_type.Response)
        except InvalidHandle:
            return
        if header is None:
            return
        try:
            future = cli.get_pending_request(header.request_id.sequence_number)
        except KeyError:
            return  # the request was cancelled
        future._set_executor(self)
        future.set_result(response)

    def _run_waitable(self, waitable: Any) -> None:
        data = waitable.take_data()
        for future in getattr(waitable, '_futures', []):
            future._set_executor(self)
        coroutine = waitable.execute(data)
        self.callbacks += 1
        try:
            coroutine.send(None)
        except StopIteration:
            return
        # it awaits something not done yet: the rest runs as a task, resumed at each wake
        # while pending, and holds its callback group meanwhile (as rclpy's executor does)
        group = getattr(waitable, 'callback_group', None)
        task = self.create_task(coroutine)
        if group is not None and group.beginning_execution(waitable):
            self._held_groups.add(group)

            def release(_: Any) -> None:
                group.ending_execution(waitable)
                self._held_groups.discard(group)
                self.wake()
            task.add_done_callback(release)

    def _run_tasks(self) -> None:
        """
        Run each pending task one step (``create_task``, futures' done callbacks).

        Once per wake, before waiting: a task that awaits a future runs again when that
        future's completion wakes the executor (its done callbacks come as new tasks).
        """
        with self._tasks_lock:
            tasks = [task for task, _, _ in self._tasks]
        if not tasks:
            return
        for task in tasks:
            if not task.executing() and not task.done():
                task()
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done() and not t[0].cancelled()]
