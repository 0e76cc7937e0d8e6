"""What every command shares: printing, the model option, the failure exception."""

import argparse
import sys

from .._core.errors import JaxcalError, JaxcalInputError


class ComputationFailed(JaxcalError):
    """A computation on valid input did not succeed (exit status 1)."""


def emit(args, payload: dict, text: str) -> None:
    """Print ``payload`` as JSON with ``--json``, else ``text``."""
    if args.json:
        from ..io.files import json_text

        sys.stdout.write(json_text(payload))
    else:
        print(text)
    sys.stdout.flush()  # a closed pipe (``| head``) shows here, where main() handles it


def model(args):
    """The manipulator ``--model`` names."""
    import jaxcal

    return jaxcal.get_model(args.model)


def error_line(errors) -> str:
    """One line of output-error statistics (a :class:`jaxcal.OutputErrorStatistics`) in um and
    urad: position, tilt (of the tool axis) and spin (about it) apart; the count of failed
    targets where there are any (the statistics are over the others)."""
    def pair(name, max_value, mean_value, scale, unit):
        return f"{name} max {float(max_value) * scale:9.3f} {unit}, mean {float(mean_value) * scale:9.3f} {unit}"

    line = "; ".join([
        pair("position", errors.max_position_error, errors.mean_position_error, 1e6, "um"),
        pair("tilt", errors.max_tilt_error, errors.mean_tilt_error, 1e6, "urad"),
        pair("spin", errors.max_spin_error, errors.mean_spin_error, 1e6, "urad"),
    ])
    failed = int(errors.n_failed)
    if failed:
        line += f" ({failed} of {int(errors.n_targets)} targets not reached, not counted)"
    return line


def task_error_line(errors, manipulator) -> str:
    """The largest task error of each task coordinate (the achieved tool's task coordinates
    minus the targets), in um and urad."""
    parts = []
    for name, unit, value in zip(manipulator.task_names, manipulator.task_units, errors.max_task_error):
        scaled, shown = float(value) * 1e6, "um" if unit == "m" else "urad"
        parts.append(f"{name} {scaled:.3f} {shown}")
    return "task error max (tool vs target): " + ", ".join(parts)


#: Help of ``--measurement``, the same for every command that takes it.
MEASUREMENT_HELP = (
    "an instrument other than the pose: Name(keyword=value, ...) with Name one of Ballbar, FixedPoint, Plane, "
    "Points, or path/to/instrument.py:ClassName(...) of your own; values in m and rad, e.g. "
    "\"Ballbar(base_pivot=(0.05, 0, 0.3), platform_pivot=(0, 0, 0.1), std=1e-6)\""
)


def instrument(args):
    """``(instrument, text)`` of ``--measurement``, or ``(None, None)`` without it."""
    text = getattr(args, "measurement", None)
    if text is None:
        return None, None
    from ..io.instruments import parse_measurement

    return parse_measurement(text, "--measurement"), text.strip()


def instrumented(manipulator, measurement):
    """``manipulator`` with the unknowns of ``measurement`` identified beside its geometry
    (:class:`jaxcal.Instrumented`), or itself where the instrument has none."""
    import jaxcal

    if measurement is None or measurement.nominal_parameters() is None:
        return manipulator
    return jaxcal.Instrumented(manipulator, measurement)


def refuse_with_instrument(args, options) -> None:
    """Refuse the pose-measurement ``options`` (``(flag, given)`` pairs) beside ``--measurement``."""
    for flag, given in options:
        if given:
            raise JaxcalInputError(f"{flag} is for pose measurements; --measurement declares its own readings and std")


def describe(measurement) -> str:
    """``6-DOF`` for a pose, ``Ballbar: distance`` for an instrument (its components)."""
    import jaxcal

    if isinstance(measurement, jaxcal.Measurement):
        return f"{measurement.dof}-DOF"
    return f"{type(measurement).__name__}: {', '.join(measurement.component_names)}"


#: The largest count an option takes (poses, steps, starts, trials, iterations, grid points):
#: what a 32-bit loop counter or array dimension can hold.
MAX_COUNT = 2**31 - 1


def _whole_number(text: str, least=None, most=None) -> int:
    """``text`` as an int within ``[least, most]`` (None: unbounded), else argparse's error."""
    what = "a whole number" if least is None else f"a whole number >= {least}"
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if least is not None and value < least:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    if most is not None and abs(value) > most:
        raise argparse.ArgumentTypeError(f"must be a whole number of at most {most}, got {text!r}")
    return value


def count_option(text: str) -> int:
    """argparse type of a count (``--poses``, ``--steps``, ...): a whole number of at most
    :data:`MAX_COUNT` in size (each command checks its own lower bound), else argparse's
    one-line error and exit status 2, never an ``OverflowError`` deep inside."""
    return _whole_number(text, most=MAX_COUNT)


def seed_option(text: str) -> int:
    """argparse type of ``--seed``: any whole number >= 0 (keys from seeds of any size:
    :mod:`jaxcal._core.seeds`), else argparse's one-line error and exit status 2."""
    return _whole_number(text, least=0)


class Progress:
    """``progress(done, total)`` for long work: on stderr, a line that rewrites itself where
    stderr is a terminal, else a plain line at every tenth of the work; each with the time
    left, estimated from the time so far."""

    def __init__(self, command: str, what: str, stream=None):
        import time

        self._clock = time.monotonic
        self._start = self._clock()
        self._label = f"jaxcal {command}: {what}"
        self._stream = sys.stderr if stream is None else stream
        self._terminal = bool(getattr(self._stream, "isatty", lambda: False)())
        self._next_tenth = 1

    def __call__(self, done: int, total: int) -> None:
        elapsed = self._clock() - self._start
        left = elapsed * (total - done) / done if done else float("nan")
        text = f"{self._label}: {done} of {total} ({100 * done / total:.0f} %), about {left:.0f} s left"
        if self._terminal:
            self._stream.write("\r" + text + ("\n" if done >= total else ""))
        elif done >= total or 10 * done >= self._next_tenth * total:
            self._stream.write(text + "\n")
            self._next_tenth = 10 * done // total + 1
        self._stream.flush()
