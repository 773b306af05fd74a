"""Size limits of the files the tool reads, checked before reading them.

A design of 50 MB is not a design; `/dev/zero` given as one must not be read
until memory runs out. Each kind of file has a limit far above any real one,
said in the message when it is exceeded.
"""
from __future__ import annotations

import os
from pathlib import Path

MIB = 1 << 20
DESIGN_YAML = 1 * MIB
URDF = 16 * MIB
DATA = 256 * MIB        # measurement CSV, result and baseline JSON

__all__ = ["DESIGN_YAML", "URDF", "DATA", "FileTooLarge", "read_limited"]


class FileTooLarge(ValueError):
    """A file beyond its kind's limit; the message says both."""


def _mib(n: int) -> str:
    return f"{n / MIB:g} MiB"


def read_limited(path, limit: int, what: str) -> bytes:
    """The bytes of `path`, refusing (FileTooLarge) a file beyond `limit`.

    The size of a regular file is checked before a byte is read; a device or
    a pipe (no size) is read up to limit + 1 bytes at most. OSError (missing,
    a folder, no permission) passes to the caller.

    >>> read_limited("/dev/zero", DESIGN_YAML, "a design file")
    Traceback (most recent call last):
    ...
    tolerance.limits.FileTooLarge: larger than the 1 MiB limit of a design file (more than 1,048,576 bytes)
    """
    path = Path(path)
    with open(path, "rb") as f:
        st = os.fstat(f.fileno())
        if st.st_size > limit:
            raise FileTooLarge(f"larger than the {_mib(limit)} limit of {what} "
                               f"({st.st_size:,} bytes)")
        data = f.read(limit + 1)
    if len(data) > limit:
        raise FileTooLarge(f"larger than the {_mib(limit)} limit of {what} "
                           f"(more than {limit:,} bytes)")
    return data
