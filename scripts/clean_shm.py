"""Remove Fast DDS shared-memory files that no running process uses (/dev/shm/fastrtps_*).

Files still opened or mapped by any process are kept, so other ROS 2 programs on the
machine are never disturbed.
"""

import glob
import os


def in_use():
    """Paths under /dev/shm that some process has open or mapped."""
    used = set()
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                try:
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if target.startswith("/dev/shm/"):
                    used.add(target)
            with open(f"/proc/{pid}/maps", encoding="utf-8", errors="replace") as f:
                for line in f:
                    if "/dev/shm/" in line:
                        used.add(line.split(None, 5)[-1].strip().replace(" (deleted)", ""))
        except OSError:
            continue
    return used


def main():
    """Delete the stale files; print how many."""
    used = in_use()
    removed = 0
    for path in glob.glob("/dev/shm/fastrtps_*") + glob.glob("/dev/shm/sem.fastrtps_*"):
        if path not in used:
            try:
                os.remove(path)
                removed += 1
            except OSError:
                pass
    return removed


if __name__ == "__main__":
    main()
