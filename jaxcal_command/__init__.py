"""The ``jaxcal`` command's entry point, kept outside the ``jaxcal`` package.

Importing ``jaxcal`` imports JAX, which takes the command's first seconds, and the command's own
Ctrl-C handling (:func:`jaxcal.cli.main`) only starts after that. Here a SIGINT handler is in
place from the first line: a Ctrl-C while the modules import is the same one line and exit
status 130 as at any later moment (a ``KeyboardInterrupt`` would not do: once JAX is imported,
its garbage-collection callback can swallow one, and the command would go on and succeed).
Nothing has been written then, so the process ends at once. After the command, while the
interpreter shuts down (JAX's exit handlers take a moment), a Ctrl-C ends the process with
130 and one line too, instead of a traceback from those handlers and status 0. Nothing else
happens here.
"""

import os
import signal
import sys

#: The exit status of an interrupted command (128 + SIGINT), as in :mod:`jaxcal.cli`.
EXIT_INTERRUPTED = 130
_MESSAGE = "jaxcal: interrupted; nothing was written\n"


def _exit_at_once(signum, frame):
    os.write(2, _MESSAGE.encode())
    os._exit(EXIT_INTERRUPTED)


def _exit_while_exiting(signum, frame):
    os.write(2, b"jaxcal: interrupted while exiting (the command had finished)\n")
    os._exit(EXIT_INTERRUPTED)


def main(argv=None) -> int:
    """Import :mod:`jaxcal.cli` and run ``jaxcal ARGV``; its exit status."""
    previous = None
    try:
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # a background job ignores it
            previous = signal.signal(signal.SIGINT, _exit_at_once)
    except ValueError:  # not the main thread
        pass
    try:
        from jaxcal.cli import main as run

        return run(argv)  # which installs its own handler for the command's run
    except KeyboardInterrupt:  # where no handler could be installed
        sys.stderr.write(_MESSAGE)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def command() -> int:
    """The installed ``jaxcal`` command: :func:`main`, then a SIGINT handler for the
    interpreter's shutdown (see the module docstring)."""
    status = main()
    try:
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
            signal.signal(signal.SIGINT, _exit_while_exiting)
    except ValueError:
        pass
    return status
