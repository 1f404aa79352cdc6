"""Print requirements.lock without the names that only exist inside the ROS 2 wheels.

``pip freeze`` of a venv with the ROS 2 PyPI wheels lists, besides ``ros-rclpy==9.1.2``, the
egg-info each wheel carries inside (``rclpy==9.1.2``, ``builtin_interfaces==2.3.0``, ...). Those are
not packages on any index, so ``pip install -r requirements.lock`` on a fresh venv fails with "No
matching distribution found for rclpy==9.1.2". A line ``X==v`` is dropped when the lock also pins
``ros-X`` (underscores as dashes): the ros- wheel brings it. Usage: lock_filter.py LOCK > OUT
"""
import re
import sys


def canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def main(argv):
    lines = open(argv[1]).read().splitlines()
    names = set()
    for line in lines:
        m = re.match(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)", line)
        if m and not line.lstrip().startswith("#"):
            names.add(canon(m.group(1)))
    dropped = []
    for line in lines:
        m = re.match(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)", line)
        if m and not line.lstrip().startswith("#"):
            n = canon(m.group(1))
            if not n.startswith("ros-") and f"ros-{n}" in names:
                dropped.append(m.group(1))
                continue
        print(line)
    print(f"lock_filter: {len(dropped)} names provided by ros- wheels left to them: "
          + " ".join(dropped), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
