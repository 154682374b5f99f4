"""`python -m ropemocap_addon COMMAND ...`: one dispatcher, one module per command.

Each command module defines ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported only when their command runs, so `info` never pays for
the tracker and the core commands work without bpy installed. Errors a user
can cause (:class:`CommandError`, :class:`ReadError`) become one line on
stderr and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from .errors import CommandError
from .session import ReadError

#: name -> (module, one-line help, needs bpy)
COMMANDS = {
    "info": ("ropemocap_addon.core.commands.info", "describe a capture file", False),
    "convert": ("ropemocap_addon.core.commands.convert", "convert a capture file (format from OUT's extension)", False),
    "track": ("ropemocap_addon.core.commands.track", "separate the rope from the character", False),
    "synth": ("ropemocap_addon.core.commands.synth", "generate a synthetic session with ground truth", False),
    "bench": ("ropemocap_addon.core.commands.bench", "run a benchmark and print what it measured", False),
    "export": ("ropemocap_addon.core.commands.export", "export tracked traces for a skeleton solver", False),
    "package": ("ropemocap_addon.core.commands.package", "build dist/ropemocap-<version>.zip (Blender's builder)",
                False),
    "build": ("ropemocap_addon.blender.batch", "make a whole .blend scene from a session (needs Blender)", True),
}

EXIT_USAGE = 2
EXIT_FAILED = 1

NEEDS_BLENDER = (
    "the '{name}' command needs Blender's Python module (bpy), which this Python does not have: "
    "run it as '.venv/bin/python -m ropemocap_addon {name} ...' after './dev setup' (installs bpy==5.0.1), "
    "or from Blender: blender --background --python tools/blender_build.py -- ..."
)


def make_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m ropemocap_addon",
                                     description="ropemocap: rope motion capture tools")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text, _needs_bpy) in COMMANDS.items():
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        if name == only:
            importlib.import_module(module_name).add_arguments(cmd)
    return parser


def _bpy_available() -> bool:
    # find_spec, not import: the core never imports bpy, it only asks whether it is there
    return importlib.util.find_spec("bpy") is not None


def main(argv=None) -> int:
    """Run one command; returns its exit status. A reader that closes the pipe (`... | head`)
    ends the run quietly (EXIT_BROKEN_PIPE), whenever it happens."""
    try:
        code = _dispatch(argv)
        sys.stdout.flush()  # here, so that a closed pipe is met inside this handler, not at exit
        return code
    except SystemExit:  # argparse's --help and usage errors
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            _reader_went_away()
        raise
    except BrokenPipeError:
        return _reader_went_away()


def _dispatch(argv) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = next((a for a in argv if not a.startswith("-")), None)
    if name is not None and name not in COMMANDS:
        print(f"ropemocap: unknown command {name!r}; commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return EXIT_USAGE
    if name is not None and COMMANDS[name][2] and not _bpy_available():
        print("ropemocap: " + NEEDS_BLENDER.format(name=name), file=sys.stderr)
        return EXIT_USAGE
    parser = make_parser(only=name)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except (CommandError, ReadError) as exc:
        print(f"ropemocap {args.command}: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_FAILED)
    except KeyboardInterrupt:
        print(f"ropemocap {args.command}: interrupted", file=sys.stderr)
        return 130


#: The exit status of a program whose reader closed the pipe (128 + SIGPIPE), as a shell reports it.
EXIT_BROKEN_PIPE = 141


def _reader_went_away() -> int:
    """`... | head`: the reader closed our stdout. Not an error to report: stop quietly. Stdout is
    pointed at devnull so that the interpreter's own flush at exit does not fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no real stdout file (tests capturing it): nothing to redirect
        pass
    return EXIT_BROKEN_PIPE
