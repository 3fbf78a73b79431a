"""The RealSense SDK (pyrealsense2): loaded with a one-line hint when the system library it needs
is missing, and its error messages on one line."""

from __future__ import annotations

import functools
import re


class RealSenseUnavailable(RuntimeError):
    """pyrealsense2 cannot be imported on this machine."""


@functools.cache
def rs():
    """The ``pyrealsense2`` module; raises RealSenseUnavailable with an install hint."""
    try:
        import pyrealsense2
    except ImportError as exc:
        if exc.__context__ is not None and isinstance(exc.__context__, KeyboardInterrupt):
            raise KeyboardInterrupt from None  # Ctrl-C during the import: pybind11 reports "initialization failed"
        if "libusb" in str(exc):
            hint = "the system library libusb-1.0 is missing: sudo apt-get install libusb-1.0-0"
        else:
            hint = "pip install pyrealsense2 (Linux x86_64/aarch64, Windows)"
        raise RealSenseUnavailable(f"pyrealsense2 cannot be imported ({exc}); {hint}") from None
    return pyrealsense2


def sdk_message(exc: BaseException) -> str:
    """The SDK's message on one line, without its request preamble and SQL text (a damaged .db3)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    text = text.split("Reason: ", 1)[-1]
    text = text.replace(" Error when processing SQL statement.", "")
    return re.sub(r" '(SELECT|INSERT|CREATE)[^']*'", "", text)
