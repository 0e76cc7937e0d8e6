"""What every command shares: printing, the model option, the failure exception."""

import sys

from .._errors import JaxcalError


class ComputationFailed(JaxcalError):
    """A computation on valid input did not succeed (exit status 1)."""


def emit(args, payload: dict, text: str) -> None:
    """Print ``payload`` as JSON with ``--json``, else ``text``."""
    if args.json:
        from .._io import json_text

        sys.stdout.write(json_text(payload))
    else:
        print(text)
    sys.stdout.flush()  # a closed pipe (``| head``) shows here, where main() handles it


def model(args):
    """The manipulator ``--model`` names."""
    import jaxcal

    return jaxcal.get_model(args.model)
