"""Without a display the CLI sends VTK straight to EGL (no "bad X server connection" warnings)."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

import pytest

from workbench import cli

needs_egl = pytest.mark.skipif(ctypes.util.find_library("EGL") is None, reason="no EGL library on this machine")

#: A small off-screen render after the CLI's choice; prints the image's grey spread.
RENDER = """
from workbench import cli
cli.prefer_egl_without_display()
import pyvista as pv
p = pv.Plotter(off_screen=True, window_size=[64, 48])
p.add_mesh(pv.Sphere(), color="red")
img = p.screenshot()
print(type(p.ren_win).__name__, float(img.std()))
"""


@needs_egl
def test_no_display_chooses_egl():
    env = {"PATH": "/usr/bin"}
    assert cli.prefer_egl_without_display(env)
    assert env[cli.VTK_WINDOW_VARIABLE] == "vtkEGLRenderWindow"


def test_a_display_or_an_earlier_choice_is_left_alone():
    env = {"DISPLAY": ":99"}
    assert not cli.prefer_egl_without_display(env)
    assert cli.VTK_WINDOW_VARIABLE not in env
    env = {cli.VTK_WINDOW_VARIABLE: "vtkOSOpenGLRenderWindow"}
    assert not cli.prefer_egl_without_display(env)
    assert env[cli.VTK_WINDOW_VARIABLE] == "vtkOSOpenGLRenderWindow"


@needs_egl
def test_render_without_display_prints_no_x_warning():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", cli.VTK_WINDOW_VARIABLE)}
    out = subprocess.run([sys.executable, "-c", RENDER], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "bad X server" not in out.stderr
    window, spread = out.stdout.split()
    assert window == "vtkEGLRenderWindow"
    assert float(spread) > 10  # a red sphere on grey, not a blank image
