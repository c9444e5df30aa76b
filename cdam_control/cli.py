"""What the package's command-line tools (cdam-sim, cdam-tune, cdam-identify, cdam-analyze)
share: a refused input ends with one line `<tool>: error: <what and why>` and exit 2; Ctrl-C
with exit 130, no traceback."""

from __future__ import annotations

import sys
from collections.abc import Callable

from cdam_common.errors import enable_faulthandler


class UsageError(Exception):
    """A command-line argument refused; the message says which and why."""


def run_main(
    prog: str,
    run_cli: Callable[[list[str] | None], int],
    argv: list[str] | None,
    refused: tuple[type[BaseException], ...],
) -> int:
    """Run a command-line tool: `run_cli(argv)`'s exit code, or 2 with one line `prog: error: ...`
    for an exception of `refused`, or 130 on Ctrl-C."""
    enable_faulthandler()
    try:
        return run_cli(argv)
    except refused as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
