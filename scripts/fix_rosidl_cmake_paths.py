"""Point the ROS wheels' rosidl Python-generator CMake exports at this machine's include directories.

The ros-jazzy-* message wheels were built on a manylinux host; their
``<prefix>/share/*/cmake/*__rosidl_generator_pyExport.cmake`` files name that host's Python and numpy include
directories (``/opt/python/cp311-cp311/...``). Configuring a package that depends on them (our msgs/) then fails
because those directories do not exist here. This rewrites every such path to ``sysconfig``'s include dir and
``numpy.get_include()``. Idempotent: files already pointing at the local paths are left untouched.

Run with the venv's interpreter: ``<venv>/bin/python scripts/fix_rosidl_cmake_paths.py``.
"""
from __future__ import annotations

import glob
import os
import re
import sys
import sysconfig

import numpy

# Any foreign python include dir (…/include/python3.NN) or numpy include dir (…/numpy/_core/include or
# …/numpy/core/include) inside the INTERFACE_INCLUDE_DIRECTORIES list; `;` and `"` delimit the entries.
_PY_INCLUDE = re.compile(r'[^;"]*/include/python3\.\d+')
_NUMPY_INCLUDE = re.compile(r'[^;"]*/site-packages/numpy/(?:_core|core)/include')


def main() -> int:
    py_include = sysconfig.get_paths()["include"]
    np_include = numpy.get_include()
    if not os.path.isfile(os.path.join(py_include, "Python.h")):
        print(f"error: Python headers missing: {py_include}/Python.h (install the python3.X-dev package)",
              file=sys.stderr)
        return 1
    pattern = os.path.join(sys.prefix, "share", "*", "cmake", "*__rosidl_generator_pyExport.cmake")
    changed = 0
    for path in sorted(glob.glob(pattern)):
        with open(path, encoding="utf-8") as f:
            text = f.read()
        new = _NUMPY_INCLUDE.sub(lambda _m: np_include, text)
        new = _PY_INCLUDE.sub(lambda _m: py_include, new)
        if new != text:
            with open(path, "w", encoding="utf-8") as f:
                f.write(new)
            changed += 1
    if changed:
        print(f"rewrote include paths in {changed} rosidl pyExport cmake file(s) -> {py_include}, {np_include}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
