"""Rewrite the include directories that the ROS 2 PyPI wheels' CMake exports took from their build machine.

The exported targets ``*__rosidl_generator_pyExport.cmake`` under ``$VENV/share`` name
``/opt/python/cp3XX-cp3XX/include/python3.X`` and that machine's numpy include directory. CMake refuses
imported targets whose include directories do not exist, so building msg_defs/ stops until they point
at this interpreter's include directory and numpy.get_include(). Idempotent: a rewritten file is left
alone. Run it with the venv's python: ``$VENV/bin/python scripts/fix_cmake_exports.py``.
"""
from __future__ import annotations

import os
import re
import sys
import sysconfig
from pathlib import Path

LINE = re.compile(r'(INTERFACE_INCLUDE_DIRECTORIES\s+")([^"]*)(")')


def replacement(entry: str, py_inc: str, np_inc: str) -> str:
    """The include directory of this machine that takes the place of a missing ``entry``."""
    if os.path.isdir(entry) or "${" in entry:
        return entry
    norm = entry.rstrip("/")
    if re.search(r"numpy/(_core|core)/include$", norm):
        return np_inc
    if re.search(r"/include/python3\.\d+$", norm):
        return py_inc
    return entry


def fix_file(path: Path, py_inc: str, np_inc: str) -> bool:
    text = path.read_text()

    def sub(m: re.Match) -> str:
        parts = [replacement(p, py_inc, np_inc) for p in m.group(2).split(";")]
        return m.group(1) + ";".join(parts) + m.group(3)

    new = LINE.sub(sub, text)
    if new != text:
        path.write_text(new)
        return True
    return False


def main(argv: list[str]) -> int:
    import numpy

    prefix = Path(argv[1]) if len(argv) > 1 else Path(sys.prefix)
    py_inc = sysconfig.get_paths()["include"]
    np_inc = numpy.get_include()
    for d in (py_inc, np_inc):
        if not os.path.isdir(d):
            print(f"fix_cmake_exports: include directory {d} does not exist", file=sys.stderr)
            return 1
    changed = 0
    unresolved = []
    for f in sorted((prefix / "share").glob("*/cmake/*.cmake")):
        try:
            text = f.read_text()
        except (UnicodeDecodeError, OSError):
            continue
        if "INTERFACE_INCLUDE_DIRECTORIES" not in text:
            continue
        if fix_file(f, py_inc, np_inc):
            changed += 1
        for m in LINE.finditer(f.read_text()):
            for p in m.group(2).split(";"):
                if p and "${" not in p and not os.path.isdir(p):
                    unresolved.append(f"{f}: {p}")
    print(f"fix_cmake_exports: rewrote {changed} file(s) to {py_inc} and {np_inc}")
    for u in unresolved:
        print(f"fix_cmake_exports: warning: include directory still missing: {u}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
