"""Command line: the only package that prints or exits (the commands here,
their terminal summaries in `summary`).

Exit codes: 0 done and spec met, 1 done and spec not met, 2 invalid input or
usage, and an output that cannot be written, 3 internal error (a bug; traceback
only with --debug), 130 interrupted (SIGINT, Ctrl-C), 143 terminated (SIGTERM).
"""
from __future__ import annotations

# each module registers its commands on `app`
from . import allocate, analyse, asbuilt, basic, calibrate, check, report  # noqa: F401
from .common import (EXIT_INPUT, EXIT_INTERNAL, EXIT_MET, EXIT_NOT_MET, InputError, app,  # noqa: F401
                     main, write_atomic, write_outputs)
from .analyse import add_calibration  # noqa: F401


if __name__ == "__main__":
    main()
