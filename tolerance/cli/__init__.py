"""Command line: the only package that prints or exits (the commands here,
their terminal summaries in `summary`).

Exit codes: 0 done and spec met, 1 done and spec not met, 2 invalid input or
usage, 3 internal error (a bug; traceback only with --debug).
"""
from __future__ import annotations

# each module registers its commands on `app`
from . import analyse, asbuilt, basic, calibrate, check, report  # noqa: F401
from .common import (EXIT_INPUT, EXIT_INTERNAL, EXIT_MET, EXIT_NOT_MET, InputError, app,  # noqa: F401
                     write_atomic)
from .analyse import add_calibration  # noqa: F401


def main():  # console script
    app()


if __name__ == "__main__":
    main()
