"""A log that says each distinct reason at most once per period."""


class Throttle:
    """Log each distinct reason at most once per period (wall seconds)."""

    def __init__(self, logger, period=1.0):
        import time
        self._clock = time.monotonic
        self.logger = logger
        self.period = period
        self.last = {}
        self.counts = {}

    def __call__(self, level, key, text):
        """Log ``text`` at ``level`` ('warning' or 'error') unless ``key`` was just logged."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = self._clock()
        if now - self.last.get(key, -1e9) >= self.period:
            self.last[key] = now
            n = self.counts[key]
            text += f" ({n} times so far)" if n > 1 else ""
            # one call site per severity: rclpy refuses a call site that changes severity
            if level == "error":
                self.logger.error(text)
            elif level == "warning":
                self.logger.warning(text)
            else:
                self.logger.info(text)
