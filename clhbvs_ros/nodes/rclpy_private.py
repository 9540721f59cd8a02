"""Every use of rclpy beyond its public API, in one module: the file to check when rclpy changes.

Written against rclpy 7.1 (Jazzy). The package takes some messages itself instead of
through an executor's callbacks, where a callback per message costs more than the work
(docs/benchmarks.md):

* :func:`unspun_node` - a helper node that no executor spins: DDS keeps what arrives for
  its subscriptions (up to their depth) with no wake-up or Python callback per message;
  the owner takes it with :func:`take_raw` / :func:`take_all_raw` when it needs it
  (homography_node's joint states for the rotation prior, the recorder's topics).
* :class:`SubscriptionWaiter` - one subscription waited on and taken by the caller's own
  thread (sim_bridge's physics loop takes its torque commands), left out of the
  executor's wait set.

The private parts used: ``Subscription.handle`` and its ``take_message(type, raw)`` (what
the executors call), and ``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet``.
"""

from rclpy.callback_groups import CallbackGroup


def unspun_node(node, suffix):
    """Return a helper node ``<node's name>_<suffix>`` for subscriptions no executor spins.

    In ``node``'s context and namespace, without rosout, parameter services or the command
    line's remaps. Take what its subscriptions hold with :func:`take_raw` or
    :func:`take_all_raw`; the owner destroys the helper.
    """
    from rclpy.node import Node
    return Node(f"{node.get_name()}_{suffix}", namespace=node.get_namespace(),
                context=node.context, use_global_arguments=False, enable_rosout=False,
                start_parameter_services=False)


def take_raw(sub):
    """Return ``(serialized bytes, message info)`` of the next message DDS holds, or None."""
    with sub.handle:
        return sub.handle.take_message(sub.msg_type, True)


def take_all_raw(sub):
    """Return ``[(serialized bytes, message info)]`` of every message DDS holds, in order."""
    out = []
    with sub.handle:
        got = sub.handle.take_message(sub.msg_type, True)
        while got is not None:
            out.append(got)
            got = sub.handle.take_message(sub.msg_type, True)
    return out


class _WaitedElsewhere(CallbackGroup):
    """Callback group of an entity the executor must leave alone (it never executes it)."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


class SubscriptionWaiter:
    """One subscription, waited on and taken by the caller's thread, not by the executor.

    The executor would rebuild its wait set of every entity of the node (services, timers,
    event handlers) for each message and hand it over to its own thread; here a wait set of
    the one subscription is waited on where the message is needed.
    """

    def __init__(self, node, sub):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self.sub = sub
        sub.callback_group = _WaitedElsewhere()       # not in the executor's wait set
        self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)

    def take(self, timeout_s=0.0):
        """Return (serialized bytes, message info) of the next message, or None.

        Waits up to ``timeout_s`` [s] for one (0: only what has come).
        """
        with self.sub.handle:
            got = self.sub.handle.take_message(self.sub.msg_type, True)
            if got is not None or timeout_s <= 0.0:
                return got
            self._ws.clear_entities()
            self._ws.add_subscription(self.sub.handle)
            self._ws.wait(int(timeout_s * 1e9))
            return self.sub.handle.take_message(self.sub.msg_type, True)
