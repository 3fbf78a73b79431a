"""The ``smartpack`` command.

Each subcommand lives in its own module that provides ``register(subparsers)``; the module's
handler returns the exit code. Bad input ends in one line on stderr and a non-zero exit.
Subcommands from outside the library (the dashboard's ``serve``, ``review`` and ``export``, in
``app/``) come as ``register`` functions of the ``smartpack.commands`` entry-point group
(pyproject.toml), listed after the library's.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import signal
import sys
from collections.abc import Callable
from importlib.metadata import entry_points

from smartpack.realsense_sdk import RealSenseUnavailable
from smartpack.sources.base import SourceError

COMMAND_GROUP = "smartpack.commands"  # entry points: ``register(subparsers)`` functions of other packages

# Modules that register subcommands, in the order ``smartpack --help`` lists them.
COMMAND_MODULES = [
    "smartpack.commands.measure",
    "smartpack.commands.check_placement",
    "smartpack.commands.bench",
    "smartpack.commands.demo",
    "smartpack.commands.simulate",
    "smartpack.commands.calibrate",
    "smartpack.commands.assortment",
    "smartpack.commands.record",
    "smartpack.commands.replay",
    "smartpack.commands.devices",
]


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, ``prog: error: message (see prog --help)``, exit 2:
    argparse's own would print the whole usage first. Subcommands' parsers are of the same class."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="smartpack", description="Smart Pack: an online object-packing station on two RealSense D435s (README.md)."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for entry in entry_points(group=COMMAND_GROUP):
        entry.load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    command = "smartpack"

    def run() -> int | None:
        nonlocal command
        args = build_parser().parse_args(argv)  # importing the commands takes a second: Ctrl-C may come here
        command = f"smartpack {args.command}"
        return args.handler(args)

    try:
        return run_script(run)  # stdout's reader gone (`smartpack demo | head`): quietly, 141
    except (CliError, ValueError, SourceError, RealSenseUnavailable) as exc:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 2
    # A path that cannot be read or written (a file for a folder, no permission, full disk), or a broken
    # pipe that is not stdout's (a child's stdin, a socket: run_script passes it on).
    except OSError as exc:
        print(f"{command}: error: {exc.strerror or exc}{f': {exc.filename}' if exc.filename else ''}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return 130


def stdout_closed() -> bool:
    """True when stdout is a pipe or socket whose reader has gone (poll reports an error or hang-up on it);
    False for a file, a terminal, or a stdout with no file descriptor (pytest's capture, a notebook)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, ValueError, OSError):  # io.UnsupportedOperation is both ValueError and OSError
        return False
    if not hasattr(select, "poll"):  # Windows: no way to ask; take the broken pipe as stdout's
        return True
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))


def stdout_gone() -> int:
    """Stop quietly when the reader of stdout has gone: exit 141, as a process killed by SIGPIPE does.

    stdout is pointed at /dev/null first, so that the interpreter's last flush does not fail again.
    """
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 128 + signal.SIGPIPE


def run_script(main: Callable[[], object]) -> int:
    """``main()``'s exit code (0 when it returns no int, as a benchmark returning its results does), or
    ``stdout_gone()``'s when its output is piped into a reader that stops early (``| head``): for
    ``main`` and the benchmark scripts, which print long tables."""
    stop = None
    try:
        try:
            code = main()
        except SystemExit as e:  # argparse's --help and errors exit from inside main, their output buffered too
            code, stop = e.code, e
        sys.stdout.flush()  # a broken pipe shows here, not at exit, when the last lines were buffered
    except BrokenPipeError:
        if not stdout_closed():  # another pipe broke (a child's stdin, a socket): the caller's to report
            raise
        return stdout_gone()
    if stop is not None:
        raise stop
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
