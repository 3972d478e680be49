"""Choose MuJoCo's offscreen OpenGL backend before mujoco is imported, then import it.

MuJoCo reads MUJOCO_GL once, when the `mujoco` package is first imported, so every module of the
simulated cell imports mujoco through here (`from gnfactor_ros.sim.gl import mujoco`). Order:
1. MUJOCO_GL set by the user: kept as it is.
2. EGL, when a display can be initialized on one of the EGL devices the way mujoco.egl does it
   (eglQueryDevicesEXT + eglGetPlatformDisplayEXT). On a machine without a GPU this is Mesa's
   software device (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri; scripts/setup.sh installs them).
3. OSMesa (Debian: libosmesa6), when its library loads.
The probe is a few ctypes calls in this process (no subprocess, no window system), so physics-only
users pay nothing noticeable. Tests therefore never need a variable exported by the user.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

LOG = logging.getLogger(__name__)

_EGL_PLATFORM_DEVICE_EXT = 0x313F


def _egl_works() -> bool:
    """True when an EGL display initializes on some device (mujoco.egl's own path)."""
    name = ctypes.util.find_library('EGL') or 'libEGL.so.1'
    try:
        egl = ctypes.CDLL(name)
    except OSError:
        return False
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    query = egl.eglGetProcAddress(b'eglQueryDevicesEXT')
    platform_display = egl.eglGetProcAddress(b'eglGetPlatformDisplayEXT')
    if not query or not platform_display:
        return False
    query_devices = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                     ctypes.POINTER(ctypes.c_int))(query)
    get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p,
                                   ctypes.c_void_p)(platform_display)
    devices = (ctypes.c_void_p * 8)()
    count = ctypes.c_int(0)
    if not query_devices(8, devices, ctypes.byref(count)):
        return False
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int),
                                  ctypes.POINTER(ctypes.c_int)]
    egl.eglTerminate.argtypes = [ctypes.c_void_p]
    for index in range(count.value):
        display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[index], None)
        major, minor = ctypes.c_int(0), ctypes.c_int(0)
        if display and egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
            egl.eglTerminate(display)
            return True
    return False


def _osmesa_loads() -> bool:
    name = ctypes.util.find_library('OSMesa') or 'libOSMesa.so.8'
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def select_backend() -> str:
    """The MUJOCO_GL value in force: the user's, else 'egl' if it works, else 'osmesa'."""
    chosen = os.environ.get('MUJOCO_GL', '').strip().lower()
    if chosen:
        return chosen
    if 'mujoco' in sys.modules:
        # Too late to choose: mujoco already picked its default (GLFW, which needs a display).
        LOG.warning('mujoco was imported before gnfactor_ros.sim.gl; MUJOCO_GL is unset, so '
                    'offscreen rendering may fail: import gnfactor_ros.sim first or set MUJOCO_GL')
        return ''
    if _egl_works():
        chosen = 'egl'
    elif _osmesa_loads():
        chosen = 'osmesa'
    else:
        LOG.warning('neither EGL nor OSMesa is usable: rendering will fail; install the Debian '
                    'packages libegl1 libegl-mesa0 libgl1-mesa-dri (or libosmesa6)')
        chosen = 'egl'
    os.environ['MUJOCO_GL'] = chosen
    if chosen == 'osmesa':
        os.environ.setdefault('PYOPENGL_PLATFORM', 'osmesa')
    return chosen


BACKEND = select_backend()
# PyOpenGL logs at INFO that its optional C accelerator is missing: noise for a CLI user.
logging.getLogger('OpenGL').setLevel(logging.WARNING)

import mujoco  # noqa: E402  (must follow select_backend: mujoco reads MUJOCO_GL on import)

__all__ = ['BACKEND', 'mujoco', 'select_backend']
