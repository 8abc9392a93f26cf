"""The ``workbench`` command line.

Each subcommand is a module in ``workbench/commands/`` with::

    NAME = "sample"                 # the subcommand
    HELP = "one line for --help"
    def register(parser): ...       # add arguments to its argparse parser
    def run(args) -> int: ...       # do it; return the exit status

They are discovered, so adding a command is adding a file.  Bad input raises
:class:`db.errors.InputError`; :func:`main` prints it as one ``error: ...``
line and exits 2, with no traceback.
"""

from __future__ import annotations

import argparse
import ctypes.util
import importlib
import os
import pkgutil
import sys
from collections.abc import MutableMapping

from db.errors import Cancelled, InputError
from workbench import __version__, commands


def _command_modules():
    mods = []
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mods.append(importlib.import_module(f"workbench.commands.{info.name}"))
    order = getattr(commands, "ORDER", [])
    return sorted(mods, key=lambda m: (order.index(m.NAME) if m.NAME in order else len(order), m.NAME))


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as our one-line ``error:`` and exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.print_usage(sys.stderr)
        raise InputError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="workbench",
        description="Viseme Workbench: from three-camera marker videos of a Mandarin speaker to a "
        "viseme database, and from Chinese text to a lip-synchronized talking head.",
    )
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.register(p)
        p.set_defaults(_run=mod.run)
    return parser


#: The VTK variable that names the render window class VTK creates (VTK >= 9.4).
VTK_WINDOW_VARIABLE = "VTK_DEFAULT_OPENGL_WINDOW"


def prefer_egl_without_display(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Without a display (no ``DISPLAY`` / ``WAYLAND_DISPLAY``) and with an EGL library, tell VTK to
    render off screen through EGL straight away: it would otherwise try X first and print "bad X
    server connection" warnings before falling back to EGL (``workbench sample``, the preview), which
    reads like a failure to an operator.  A choice already in the environment is kept.  Returns
    whether the variable now names EGL."""
    if not environ.get("DISPLAY") and not environ.get("WAYLAND_DISPLAY") and ctypes.util.find_library("EGL"):
        environ.setdefault(VTK_WINDOW_VARIABLE, "vtkEGLRenderWindow")
    return environ.get(VTK_WINDOW_VARIABLE) == "vtkEGLRenderWindow"


def main(argv: list[str] | None = None) -> int:
    prefer_egl_without_display()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "_run", None):
            parser.print_help()
            return 2
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Cancelled:
        print("error: cancelled; nothing was written under the final name", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted; nothing was written under the final name", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
