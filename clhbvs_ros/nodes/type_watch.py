"""Name a publisher of the wrong type on a node's input topics (DDS never delivers it)."""


class TypeWatch:
    """Name, once each, a publisher of the wrong type on a node's input topics.

    DDS never matches a publisher of another type, so its messages silently never arrive;
    this says so: ``publisher /node on /topic has type T, expected E; its messages are not
    received``. Discovery can report an endpoint before its node's name: an unnamed
    publisher is awaited up to ``name_wait_s`` before it is reported without the name.
    """

    UNKNOWN = "_NODE_NAME_UNKNOWN_"

    def __init__(self, node, topics, period_s=0.5, name_wait_s=3.0):
        import time
        self._clock = time.monotonic
        self.node = node
        self.topics = {t: ty for t, ty in topics.items() if t}
        self.name_wait_s = name_wait_s
        self.reported = set()
        self.unnamed_since = {}
        self.counts = {}
        node.create_timer(period_s, self.check)

    def check(self):
        """Look at the publishers of each topic whose count changed (or still unnamed)."""
        now = self._clock()
        for topic, expected in self.topics.items():
            n = self.node.count_publishers(topic)
            if n == self.counts.get(topic) and not self.unnamed_since:
                continue
            pending = False
            for info in self.node.get_publishers_info_by_topic(topic):
                if info.topic_type == expected:
                    continue
                gid = bytes(info.endpoint_gid)
                named = info.node_name != self.UNKNOWN
                if not named and now - self.unnamed_since.setdefault(gid, now) < \
                        self.name_wait_s:
                    pending = True
                    continue
                self.unnamed_since.pop(gid, None)
                who = (f"{info.node_namespace.rstrip('/')}/{info.node_name}" if named
                       else "a publisher whose node has no name (not a ROS node?)")
                key = (topic, who, info.topic_type, b"" if named else gid)
                if key not in self.reported:
                    self.reported.add(key)
                    self.node.get_logger().error(
                        f"publisher {who} on {topic} has type {info.topic_type}, expected "
                        f"{expected}; its messages are not received")
            if not pending:
                self.counts[topic] = n
