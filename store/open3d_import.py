"""Import open3d on machines without the system ``libusb-1.0``.

open3d's native module links against ``libusb-1.0.so.0``, which a fresh Debian machine lacks.
The ``libusb-package`` wheel ships that library; loading it with ``RTLD_GLOBAL`` before the
first ``import open3d`` satisfies the dynamic linker without root or apt.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from types import ModuleType


@functools.cache
def open3d() -> ModuleType:
    """Return the ``open3d`` module, preloading a bundled libusb when the system has none."""
    if ctypes.util.find_library("usb-1.0") is None:
        try:
            import libusb_package
        except ImportError:  # pragma: no cover - only without the dependency
            pass
        else:
            path = libusb_package.get_library_path()
            if path is not None:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    import open3d as o3d

    return o3d
