"""The 1 kHz joint states, franka_ros2's republish of them and /clock, in sim time."""

from clhbvs_ros.lib.cdr import clock, JointStateSerializer


class JointStatePublisher:
    """Publish each step's joint state (q [rad], dq [rad/s], effort [N m]) and the clock.

    ``pub_rejs`` (franka_ros2, else None): joint_state_publisher's republish every
    ``republish_ticks`` steps. ``contract`` (franka_contract.FrankaContract): after a
    reflex the joint states are silent and only the clock goes on.
    """

    def __init__(self, phys, names, pub_js, pub_rejs, pub_clock, republish_ticks, contract):
        self.phys = phys
        self.pub_js = pub_js
        self.pub_rejs = pub_rejs
        self.pub_clock = pub_clock
        self.republish_ticks = republish_ticks
        self.contract = contract
        self._js = JointStateSerializer(names)
        self._prev_state = None                   # franka_ros2: the republisher's latest input

    def publish(self):
        """Publish the state at the physics' time; return the true qpos (a copy)."""
        q, dq, eff = self.phys.joint_state()
        ns = int(round(self.phys.time * 1e9))
        sec, nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        if self.contract.silent:                  # after a reflex: silent
            self.pub_clock.publish(clock(sec, nanosec))
            return self.phys.data.qpos.copy()
        self.pub_js.publish(self._js.serialize(sec, nanosec, q, dq, eff))
        if self.pub_rejs is not None:
            # joint_state_publisher: its own timer republishes the latest broadcaster message
            # it has (here: the previous tick's), stamped with its own clock
            if self._prev_state is not None and self.phys.steps % self.republish_ticks == 0:
                self.pub_rejs.publish(self._js.serialize(sec, nanosec, *self._prev_state))
            self._prev_state = (q, dq, eff)
        self.pub_clock.publish(clock(sec, nanosec))
        return self.phys.data.qpos.copy()        # the true pose (the camera's), not q
