"""``LeanExecutor``: rclpy's single-threaded executor without rebuilding its wait set in Python on every wake.

rclpy's ``SingleThreadedExecutor`` (Jazzy) builds, for every wait, the lists of every node's entities, enters each
handle's context, makes a new ``rcl`` wait set, adds every entity, waits, then wraps each ready callback in a
``Task`` (a coroutine) and wakes itself through its guard condition. For the nodes of the chain that is most of
their CPU per message (``scripts/bench_latency.py``: about 1 ms of CPU per wake on this machine, where the
callbacks themselves take 0.1-0.6 ms). ``LeanExecutor`` keeps the same ``rcl`` wait and the same dispatch rules
and does the bookkeeping once:

- the *plan* (the entity lists, their handles held entered, one ``_rclpy.WaitSet`` sized for them) is built on
  the first spin and again after anything that can change it: ``add_node``/``remove_node``, and the executor's
  own guard condition, which rclpy triggers whenever a node creates or destroys an entity (``Node._wake_executor``)
  or a task is created; ``shutdown`` releases it;
- each wait clears the wait set, adds the planned entities (C calls) and waits; then every ready entity of that
  wait is handled once, in rclpy's order (waitables, timers, subscriptions, guard conditions, clients, services):
  a plain subscription or timer callback is called directly (rclpy's ``take_message`` / ``call_timer``, the
  callback with the message or the message and its info, as ``Subscription`` says); everything else (services,
  clients, guard conditions, waitables such as QoS events, and coroutine callbacks) goes through rclpy's own
  handler (``Task``), and an unfinished task is resumed on later spins, as rclpy does.

What it does not do: callback groups are not consulted (one thread runs every callback to completion, in order,
so a mutually exclusive group is never entered twice; with coroutine callbacks suspended across spins, use rclpy's
executors), and one ``spin_once`` handles every entity that the wait found ready (rclpy: one callback per call),
unless ``stop()`` (checked between two callbacks) says to stop.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities


class _Plan:
    """The entities of the executor's nodes, their handles entered for the plan's life, and a wait set for them."""

    def __init__(self, executor: LeanExecutor, nodes: list[Node]) -> None:
        self.stack = ExitStack()
        self.subscriptions: list[tuple[Any, Any, Node, bool]] = []  # (entity, handle, node, direct call)
        self.timers: list[tuple[Any, Any, Node, bool]] = []
        self.guards: list[tuple[Any, Any, Node]] = []
        self.clients: list[tuple[Any, Any, Node]] = []
        self.services: list[tuple[Any, Any, Node]] = []
        self.waitables: list[tuple[Any, Node]] = []
        count = NumberOfEntities()
        try:
            for node in nodes:
                for sub in node.subscriptions:
                    if self._enter(sub.handle):
                        self.subscriptions.append((sub, sub.handle, node, _plain(sub.callback)))
                for tmr in node.timers:
                    if self._enter(tmr.handle):
                        self.timers.append((tmr, tmr.handle, node, _plain(tmr.callback)))
                for gc in node.guards:
                    if self._enter(gc.handle):
                        self.guards.append((gc, gc.handle, node))
                for cli in node.clients:
                    if self._enter(cli.handle):
                        self.clients.append((cli, cli.handle, node))
                for srv in node.services:
                    if self._enter(srv.handle):
                        self.services.append((srv, srv.handle, node))
                for waitable in node.waitables:
                    if self._enter(waitable):
                        self.waitables.append((waitable, node))
                        count += waitable.get_num_entities()
            self.own_guards = [gc.handle for gc in (executor._guard, executor._sigint_gc) if self._enter(gc.handle)]
            self.stack.enter_context(executor._context.handle)  # type: ignore[arg-type]
            self.wait_set = _rclpy.WaitSet(
                count.num_subscriptions + len(self.subscriptions),
                count.num_guard_conditions + len(self.guards) + len(self.own_guards),
                count.num_timers + len(self.timers),
                count.num_clients + len(self.clients),
                count.num_services + len(self.services),
                count.num_events,
                executor._context.handle,
            )
        except BaseException:
            self.stack.close()
            raise

    def _enter(self, handle: Any) -> bool:
        try:
            self.stack.enter_context(handle)
        except InvalidHandle:  # destroyed meanwhile: not waited on
            return False
        return True

    def close(self) -> None:
        self.stack.close()


def _plain(callback: Any) -> bool:
    """True when ``callback`` can be called directly (not a coroutine function)."""
    return not inspect.iscoroutinefunction(callback)


#: The private parts of rclpy's ``Executor`` (7.1.x, the pinned Jazzy wheel) this executor uses, checked when one
#: is made, so that another rclpy fails at once with a clear error instead of in the middle of a spin.
_EXECUTOR_INTERNALS = (
    "_context",
    "_guard",
    "_sigint_gc",
    "_is_shutdown",
    "_work_tracker",
    "_tasks",
    "_tasks_lock",
    "_make_handler",
    "_take_timer",
    "_take_subscription",
    "_take_guard_condition",
    "_take_client",
    "_take_service",
    "_take_waitable",
)
_MODULE_INTERNALS = ("WaitSet",)


class LeanExecutor(SingleThreadedExecutor):
    """A single-threaded executor with a wait set planned once; see the module docstring.

    ``stop`` (optional): checked between two callbacks of one wait; when it returns True the rest of that wait's
    work is left (in rcl: the messages stay queued) and ``spin_once`` returns.
    """

    def __init__(self, *, context: Context | None = None, stop: Callable[[], bool] | None = None) -> None:
        super().__init__(context=context)
        missing = [name for name in _EXECUTOR_INTERNALS if not hasattr(self, name)]
        missing += [name for name in _MODULE_INTERNALS if not hasattr(_rclpy, name)]
        if missing:
            raise RuntimeError(
                f"LeanExecutor: expected rclpy 7.1 (Jazzy) internals {', '.join(missing)}, not found in this rclpy; "
                f"set CRS_EXECUTOR=single for rclpy's own SingleThreadedExecutor"
            )
        self._plan: _Plan | None = None
        self._stop = stop or (lambda: False)
        #: waits done and callbacks run (for tests and benchmarks)
        self.waits = 0
        self.callbacks = 0

    # -- the plan follows the node set and the nodes' entities ------------------------------------------------

    def add_node(self, node: Node) -> bool:
        self._drop_plan()
        return super().add_node(node)

    def remove_node(self, node: Node) -> None:
        self._drop_plan()
        super().remove_node(node)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._drop_plan()
        return super().shutdown(timeout_sec)

    def _drop_plan(self) -> None:
        plan, self._plan = self._plan, None
        if plan is not None:
            plan.close()

    # -- one wait and its work ------------------------------------------------------------------------------------

    def spin_once(self, timeout_sec: float | None = None) -> None:
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        self._resume_tasks()
        try:
            plan = self._fill_wait_set()
        except InvalidHandle:  # an entity was destroyed since the plan (its wake-up is still pending): plan again
            self._drop_plan()
            plan = self._fill_wait_set()
        ws = plan.wait_set
        ws.wait(timeout_sec_to_nsec(timeout_sec))
        self.waits += 1
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        with self._work_tracker:
            self._dispatch(plan, ws)

    def _fill_wait_set(self) -> _Plan:
        if self._plan is None:
            self._plan = _Plan(self, self.get_nodes())
        plan = self._plan
        ws = plan.wait_set
        ws.clear_entities()
        for _, handle, _, _ in plan.subscriptions:
            ws.add_subscription(handle)
        for _, handle, _ in plan.clients:
            ws.add_client(handle)
        for _, handle, _ in plan.services:
            ws.add_service(handle)
        for _, handle, _, _ in plan.timers:
            ws.add_timer(handle)
        for _, handle, _ in plan.guards:
            ws.add_guard_condition(handle)
        for handle in plan.own_guards:
            ws.add_guard_condition(handle)
        for waitable, _ in plan.waitables:
            waitable.add_to_wait_set(ws)
        return plan

    def _dispatch(self, plan: _Plan, ws: Any) -> None:
        guards_ready = ws.get_ready_entities("guard_condition")
        if self._guard.handle.pointer in guards_ready:  # entities or nodes changed, or a task was created
            self._drop_plan()
        for waitable, node in plan.waitables:
            if waitable.is_ready(ws) and not self._stop():
                self._run_handler(waitable, node, self._take_waitable)
        timers_ready = ws.get_ready_entities("timer")
        for tmr, handle, node, direct in plan.timers:
            if handle.pointer in timers_ready and not self._stop():
                try:
                    if not handle.is_timer_ready():  # rclpy's check (a cancelled timer can be in the ready list)
                        continue
                    if direct:
                        handle.call_timer()
                except InvalidHandle:  # destroyed by an earlier callback of this wait
                    continue
                if direct:
                    self.callbacks += 1
                    tmr.callback()
                else:
                    self._run_handler(tmr, node, self._take_timer)
        subs_ready = ws.get_ready_entities("subscription")
        for sub, handle, node, direct in plan.subscriptions:
            if handle.pointer in subs_ready and not self._stop():
                if direct:
                    try:
                        msg_info = handle.take_message(sub.msg_type, sub.raw)
                    except InvalidHandle:  # destroyed by an earlier callback of this wait
                        continue
                    if msg_info is None:
                        continue
                    self.callbacks += 1
                    if sub._callback_type is Subscription.CallbackType.MessageOnly:
                        sub.callback(msg_info[0])
                    else:
                        sub.callback(*msg_info)
                else:
                    self._run_handler(sub, node, self._take_subscription)
        for gc, handle, node in plan.guards:
            if handle.pointer in guards_ready and not self._stop():
                self._run_handler(gc, node, self._take_guard_condition)
        if plan.clients:
            clients_ready = ws.get_ready_entities("client")
            for cli, handle, node in plan.clients:
                if handle.pointer in clients_ready and not self._stop():
                    self._run_handler(cli, node, self._take_client)
        if plan.services:
            services_ready = ws.get_ready_entities("service")
            for srv, handle, node in plan.services:
                if handle.pointer in services_ready and not self._stop():
                    self._run_handler(srv, node, self._take_service)

    def _run_handler(self, entity: Any, node: Node, take: Callable[[Any], Any]) -> None:
        """rclpy's own path for one entity: its handler ``Task`` made and run (resumed later if it awaits)."""
        self.callbacks += 1
        handler = self._make_handler(entity, node, take)
        handler()
        if handler.done():
            exception = handler.exception()
            if exception is not None:
                raise exception

    def _resume_tasks(self) -> None:
        """Run the tasks that are pending (made by ``create_task``, or suspended in an ``await``) once, before the
        wait, as rclpy does; done tasks are dropped, and the exception of one that failed is raised."""
        with self._tasks_lock:
            if not self._tasks:
                return
            self._tasks = [entry for entry in self._tasks if not entry[0].done()]
            pending = [entry[0] for entry in self._tasks]
        for task in pending:
            if not task.executing() and not task.done():
                task()
                exception = task.exception() if task.done() else None
                if exception is not None:
                    raise exception
