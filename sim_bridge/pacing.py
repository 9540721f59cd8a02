"""How the physics loop keeps time: the start, the lockstep wait and the wall-clock pace.

Lockstep: each step waits for the command that answers its joint state (up to
lockstep_timeout_s [s, wall]). Realtime: sim time is paced to the wall clock. Both can wait
at the start until the controller and the pipeline are up (:func:`wait_for_partner`).
"""

import time


def wait_for_partner(node, pub_js, pub_img, cmd_topic, n_subscribers, publishers, running):
    """Start once a controller listens to joint states and commands.

    Used in lockstep, and in realtime with wait_in_realtime: waits for ``n_subscribers``
    subscribers of the joint states (``pub_js``), a publisher on ``cmd_topic`` and one on
    each topic of ``publishers`` (wait_for_publishers; empty names ignored) and, with those,
    a subscriber of the images (``pub_img``). Returns early once ``running()`` is False.
    """
    said = False
    while running():
        topics = [t for t in publishers if t]
        if pub_js.get_subscription_count() >= n_subscribers and \
                node.count_publishers(cmd_topic) > 0 and \
                all(node.count_publishers(t) > 0 for t in topics) and \
                (not topics or pub_img.get_subscription_count() > 0):
            # let the pipeline's own links match (features -> homography -> controller):
            # a first frame lost in discovery makes the controller give it up after
            # vision_wait_timeout_s and start later, and the run differs (0.2 s lost it
            # under load)
            time.sleep(1.0 if topics else 0.0)
            return
        if not said:
            node.get_logger().info(f"lockstep: waiting for {n_subscribers} "
                                   f"subscriber(s) of {pub_js.topic_name} and "
                                   f"publishers on {', '.join([cmd_topic] + topics)}")
            said = True
        time.sleep(0.01)


class LockstepWait:
    """Lockstep: wait for the command that answers a step's joint state.

    ``commands``: the intake (commands.CommandIntake), whose commands are applied as they
    come; ``timeout_s``: lockstep_timeout_s [s, wall]; ``frame_repeat_s``:
    lockstep_frame_repeat_s [s, wall] (0: never), after which ``repeat_last_frame()`` is
    called, then every as long; ``running()``: False once the node stops.
    """

    def __init__(self, commands, timeout_s, frame_repeat_s, repeat_last_frame, running):
        self.commands = commands
        self.timeout_s = timeout_s
        self.frame_repeat_s = frame_repeat_s
        self.repeat_last_frame = repeat_last_frame
        self.running = running

    def wait(self, answered):
        """Apply commands until ``answered()``; return it (False: timed out or stopping).

        In 0.1 s slices: SIGINT must not wait out lockstep_timeout_s.
        """
        ok = answered()
        start = time.monotonic()
        deadline = start + self.timeout_s
        repeat_s = self.frame_repeat_s
        repeat_at = start + repeat_s
        while not ok and self.running():
            now = time.monotonic()
            left = deadline - now
            if left <= 0.0:
                break
            if repeat_s > 0 and now >= repeat_at:
                repeat_at = now + repeat_s
                self.repeat_last_frame()
            self.commands.apply_next(min(0.1, left))
            ok = answered()
        return ok


class WallClockPacer:
    """Pace sim time to the wall clock from an anchor: (wall [s, monotonic], sim [s])."""

    def __init__(self):
        self.anchor = None

    def start(self, sim_t):
        """Anchor now at sim time ``sim_t`` [s]."""
        self.anchor = (time.monotonic(), sim_t)

    def clear(self):
        """Forget the anchor: the next :meth:`pace` anchors anew."""
        self.anchor = None

    def pace(self, sim_t):
        """Sleep until as much wall time as sim time has passed since the anchor.

        Sleeping is cheaper than waiting on the commands, which only apply at the next
        step (taken then, all that came). Without an anchor: anchored at ``sim_t``.
        """
        if self.anchor is None:
            self.start(sim_t)
        wall0, sim0 = self.anchor
        delay = wall0 + (sim_t - sim0) - time.monotonic()
        if delay > 0:
            time.sleep(delay)
