"""User-facing errors and the command-line wrapper every CREMA-HW tool uses.

A :class:`CremaError` is a problem with the user's input (a missing file, a mesh that is
not a mesh, a scene that does not fit). Command-line entry points print it as one line on
stderr and exit with status 2, without a traceback and without leaving half-written files
(outputs are written through :func:`atomic_write`).
"""

import os
import sys
import tempfile
from contextlib import contextmanager

__all__ = ["CremaError", "run_cli", "atomic_write", "progress"]


class CremaError(Exception):
    """An error in what the user asked for, reported as a single line."""


def run_cli(main, argv=None):
    """Run ``main(argv)`` and turn :class:`CremaError` into one stderr line and exit 2."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "crema"
    try:
        code = main(argv)
    except CremaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(130)
    sys.exit(code or 0)


@contextmanager
def atomic_write(path, mode="wb"):
    """Open a temporary file beside ``path`` and move it into place only on success."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise CremaError(f"output directory {directory!r} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def progress(message, *, file=None):
    """Print a progress line on stderr (kept off stdout so summaries stay parseable)."""
    print(message, file=file or sys.stderr, flush=True)
