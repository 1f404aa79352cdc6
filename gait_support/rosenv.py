"""The environment every gait_support node process and test runs in (no rclpy import).

ROS 2 here comes from PyPI wheels (kilted) with Fast DDS. Three things must hold for every process:

* ``RMW_IMPLEMENTATION=rmw_fastrtps_cpp``;
* discovery and data stay on this machine: the Fast DDS profile ``config/fastdds_localhost.xml``
  (data and discovery by UDPv4 on 127.0.0.1, 4 MiB socket buffers, unicast discovery to initial
  peers on 127.0.0.1; a shared-memory transport is declared but carries nothing) given by
  ``FASTDDS_DEFAULT_PROFILES_FILE``, with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` so that
  rmw_fastrtps does not override the profile's locators;
* a ``ROS_DOMAIN_ID`` (tests: one per session, the machine is shared) and a ``ROS_LOG_DIR``.

Child processes must inherit the environment *whole*: the wheels' ``ros_wheels_bootstrapper`` re-execs
Python once with ``LD_LIBRARY_PATH`` set and marks it with ``_ROS_WHEELS_BOOTSTRAP_COMPLETE=1``; a child
that gets the mark without that ``LD_LIBRARY_PATH`` cannot load ``librcl*.so``. Use
:func:`child_environment` (``os.environ`` plus :func:`ros_environment`) for ``subprocess`` calls.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

PROFILE_NAME = "fastdds_localhost.xml"
PACKAGE = "gait_support"
_BOOTSTRAP_MARK = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"


def _share_dirs() -> list[Path]:
    """Candidate install prefixes' ``share/gait_support`` directories (venv, then AMENT_PREFIX_PATH)."""
    prefixes = [Path(sys.prefix)]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    out, seen = [], set()
    for p in prefixes:
        d = p / "share" / PACKAGE
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


def find_config(name: str) -> Path:
    """A file of ``config/``: next to the package in a checkout, else the installed share dir."""
    candidates = [Path(__file__).resolve().parent.parent / "config" / name]
    candidates += [d / "config" / name for d in _share_dirs()]
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f"{name} not found; looked in: " + ", ".join(str(c) for c in candidates))


def fastdds_profile() -> Path:
    """Path of the loopback-only Fast DDS profile."""
    return find_config(PROFILE_NAME)


def default_log_dir() -> Path:
    """ROS's own default, ``$ROS_HOME/log`` or ``~/.ros/log``."""
    ros_home = os.environ.get("ROS_HOME")
    return Path(ros_home) / "log" if ros_home else Path.home() / ".ros" / "log"


def ros_environment(domain_id: int | None = None, log_dir: str | os.PathLike | None = None) -> dict:
    """The ROS 2 variables a gait_support process needs (only those; merge into ``os.environ``).

    ``domain_id``: None keeps ``$ROS_DOMAIN_ID`` if set, else 0. ``log_dir``: None keeps
    ``$ROS_LOG_DIR`` if set, else ROS's default (``~/.ros/log``).
    """
    if domain_id is None:
        domain_id = int(os.environ.get("ROS_DOMAIN_ID") or 0)
    domain_id = int(domain_id)
    if not 0 <= domain_id <= 232:
        raise ValueError(f"ROS_DOMAIN_ID {domain_id} out of range 0..232")
    if log_dir is None:
        log_dir = os.environ.get("ROS_LOG_DIR") or default_log_dir()
    return {
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "FASTDDS_DEFAULT_PROFILES_FILE": str(fastdds_profile()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_LOG_DIR": str(log_dir),
    }


def ros_library_dirs(prefix: str | os.PathLike | None = None) -> list[str]:
    """The directories the wheels' bootstrap puts on LD_LIBRARY_PATH for this venv (``prefix``)."""
    prefix = Path(sys.prefix if prefix is None else prefix)
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    dirs = [str(prefix / "lib")]
    if site.is_dir():
        dirs += sorted(str(p.resolve()) for p in site.glob("ros_*.libs") if p.is_dir())
    return dirs


def repair_library_path(env: dict) -> dict:
    """Make ``env`` consistent for the ROS wheels' bootstrap (in place; returns it).

    If it carries the bootstrap mark, its LD_LIBRARY_PATH must hold this venv's ROS library
    directories: missing ones are put in front. (``import opensim`` replaces LD_LIBRARY_PATH in
    os.environ with PATH, so a ROS child started after it would otherwise fail to load librcl*.so.)
    """
    if env.get(_BOOTSTRAP_MARK):
        parts = [p for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
        missing = [d for d in ros_library_dirs() if d not in parts]
        if missing:
            env["LD_LIBRARY_PATH"] = os.pathsep.join(missing + parts)
    return env


def repair_environ() -> None:
    """:func:`repair_library_path` on this process's ``os.environ`` (call after ``import opensim``)."""
    env = dict(os.environ)
    repair_library_path(env)
    if env.get("LD_LIBRARY_PATH") != os.environ.get("LD_LIBRARY_PATH"):
        os.environ["LD_LIBRARY_PATH"] = env["LD_LIBRARY_PATH"]


def child_environment(domain_id: int | None = None, log_dir: str | os.PathLike | None = None,
                      base: dict | None = None, **extra: str) -> dict:
    """A whole environment for a child process: ``base`` (default ``os.environ``) + ROS variables.

    Keeps LD_LIBRARY_PATH and the bootstrap mark consistent (see :func:`repair_library_path`).
    """
    env = dict(os.environ if base is None else base)
    env.update(ros_environment(domain_id, log_dir))
    env.update({k: str(v) for k, v in extra.items()})
    repair_library_path(env)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def apply(domain_id: int | None = None, log_dir: str | os.PathLike | None = None) -> dict:
    """Set the ROS variables in this process's ``os.environ`` (before ``rclpy.init``); returns them."""
    env = ros_environment(domain_id, log_dir)
    os.environ.update(env)
    return env


def _main(argv: list[str]) -> int:
    """``python -m gait_support.rosenv [DOMAIN_ID]``: print ``export`` lines for a shell."""
    import shlex

    domain = int(argv[1]) if len(argv) > 1 and argv[1] else None
    for k, v in ros_environment(domain).items():
        print(f"export {k}={shlex.quote(v)}")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv))
