"""Exit codes and the one place where a command's errors become them.

Exit codes: 0 success, 2 invalid input (one line on stderr, no traceback), 3 no solution or the
solver did not converge (the status and its reason on stderr), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import sys

from hoppercas.status import Status

__all__ = ["EXIT_OK", "EXIT_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "exit_code", "run"]

EXIT_OK, EXIT_INPUT, EXIT_FAILED = Status.OK.exit_code, Status.INVALID_INPUT.exit_code, Status.NOT_CONVERGED.exit_code
#: Ctrl-C: the shell's code for SIGINT (128 + 2), on every command.
EXIT_INTERRUPTED = 130


def exit_code(result) -> int:
    """The status's exit code (0 success, 3 no answer); on failure the reason on stderr."""
    if not result.success:
        print(f"hoppercas: {result.status.name}: {result.message}", file=sys.stderr)
    return result.status.exit_code


def run(command: str, handler, args) -> int:
    """``handler(args)``'s exit code; invalid input, Ctrl-C and a closed pipe end in one line (or none).

    Parameters
    ----------
    command : str
        The subcommand's name, for the line that says it was interrupted.
    handler : callable
        The subcommand: takes the parsed arguments, returns an exit code.
    args : argparse.Namespace
        The parsed arguments.

    Returns
    -------
    int
        The handler's exit code; :data:`EXIT_INPUT` on a ``ValueError`` (its message on stderr),
        :data:`EXIT_INTERRUPTED` on Ctrl-C, :data:`EXIT_OK` when the reader of stdout stopped early.
    """
    try:
        return handler(args)
    except ValueError as exc:
        print(f"hoppercas: invalid input: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:  # sweep, atlas and size --from say what they kept; the rest keep nothing
        print(f"hoppercas: interrupted ({command})", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader stopped early (`| head`): no traceback, and no second error at exit
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
