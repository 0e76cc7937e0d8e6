"""The ``jaxcal`` command line: it parses, calls the public API and prints, nothing more.

All quantities in SI units (m, rad); ``--json`` prints JSON.

Exit status, one contract for every command, kept in :func:`main` (``docs/cli.md``'s "Exit
status" section says the same):

- 0: success.
- 1: a computation on valid input failed: forward kinematics or an identification did not
  converge, targets cannot be reached (``evaluate``: any target; ``compensate``: every target;
  the count is given and no statistic of a failed target is printed as a number).
- 2: bad input: arguments, files, paths (every output path is checked before computing),
  and a model or instrument of the user's own whose code raises (the message names its method, file and
  line).
- 130: interrupted (Ctrl-C): one line on stderr naming any output file already complete (a
  command that writes two writes them one after the other), no partial output file.
- 141: stdout closed by its reader (``jaxcal ... | head``): the command stops quietly, as
  programs killed by SIGPIPE do (128 + 13).
- 70: an internal error (a bug in jaxcal): the traceback is shown, with a line asking to
  report it.

A message is one line on stderr, ``jaxcal COMMAND: error|failed: ...``; NumPy's
``RuntimeWarning`` s (overflow, invalid value) are not shown: a result that is not finite says
so in its own diagnostics.
"""

import argparse
import os
import re
import signal
import sys
import traceback
import warnings

from .._core.errors import JaxcalError, JaxcalInputError
from .._core.model_errors import describe_model_error, loaded_model_files, user_traceback
from . import _calibration_commands, _design_commands, _model_commands, _simulate_command, _study_commands
from ._common import MEASUREMENT_HELP, ComputationFailed, count_option, seed_option

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 70, 130, 141

_EPILOG = "Units: lengths in m, angles in rad; orientation angles (alpha, beta, gamma) are the " \
    "intrinsic x-y'-z'' sequence, R = Rx(alpha) Ry(beta) Rz(gamma)."


class _Parser(argparse.ArgumentParser):
    """argparse's parser, reading ``-1e-6`` as a number (argparse itself knows ``-1`` and ``-1.5``
    only, and takes ``-1e-6`` for an option); its sub-commands' parsers are of this class too."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def build_parser() -> argparse.ArgumentParser:
    from .._identification.identifiability import IDENTIFIED_SETS
    from ..io.measurement_files import MEASUREMENT_FORMAT
    from .._calibration.methods import DEFAULT_MAX_ITERATIONS, DEFAULT_METHOD, DEFAULT_RULE, METHODS, ROBUST_MAX_ITERATIONS, RULES
    from .._identification.robust import ROBUST_LOSSES, ROBUST_SCALES
    from ..models import MODELS

    parser = _Parser(
        prog="jaxcal", description="Kinematic calibration of parallel manipulators (JAX).", epilog=_EPILOG
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name, help_text, description=None, raw=False):
        p = sub.add_parser(
            name, help=help_text, description=description or help_text, epilog=_EPILOG,
            formatter_class=argparse.RawDescriptionHelpFormatter if raw else argparse.HelpFormatter,
        )
        p.add_argument("--json", action="store_true", help="print JSON on stdout")
        return p

    def model_option(p):
        p.add_argument("--model", required=True,
                       help=f"a built-in model ({', '.join(sorted(MODELS))}), or a model of your own: "
                       "path/to/robot.py:ClassName or package.module:ClassName")

    def frame_options(p, verb):
        p.add_argument("--frame", choices=("base", "instrument"), default="base",
                       help="measured in the base frame or in the instrument's own frame, whose transform is "
                       f"{'identified' if verb == 'identify' else 'simulated'} (base)")
        if verb == "identify":
            p.add_argument("--target", choices=("known", "unknown"), default="known",
                           help="the measured point known, or identified with the geometry (known)")
        else:
            p.add_argument("--instrument-pose", default="1.8,-0.9,0.4,0.05,-0.08,0.7",
                           help="with --frame instrument: the base frame's pose in the instrument frame, "
                           "x,y,z in m, alpha,beta,gamma in rad (1.8,-0.9,0.4,0.05,-0.08,0.7)")
            p.add_argument("--clean-out",
                           help="with --frame instrument or --target-offset: also write the same machine's measurements "
                           "(same commands and noise) in the base frame at the true point, without blunders")
            p.add_argument("--target-offset",
                           help="the true measured point's offset dx,dy,dz (m) from the model's measurement point; "
                           "the file's header then says 'measurement_point_m: unknown'")

    command("models", "list the available manipulator models")
    p = command("params", "print the nominal geometric parameters (m, rad)")
    model_option(p)
    p = command("fk", "forward kinematics: actuator inputs (m) to the full 6-DOF pose")
    model_option(p)
    p.add_argument("--q", required=True, help="actuator inputs in m, comma separated")
    p = command("identifiability", "numerical rank and base parameter set of the complete model")
    model_option(p)
    p.add_argument("--dof", type=int, choices=(6, 5, 3), help="measured DOF (6)")
    p.add_argument("--poses", type=count_option, default=50, help="number of random poses (50)")
    p.add_argument("--seed", type=seed_option, default=0, help="PRNG seed for the poses (0)")
    p.add_argument("--rtol", type=float, default=1e-8, help="relative singular-value tolerance (1e-8)")
    p.add_argument("--measurement", help=MEASUREMENT_HELP + " (instead of --dof): its unknowns identified with the geometry")
    frame_options(p, "identify")
    p = command("simulate", "simulate measurements of a real machine (nominal + random errors)")
    model_option(p)
    p.add_argument("--dof", type=int, choices=(6, 5, 3), help="measured DOF (6, or the plan's)")
    p.add_argument("--poses", type=count_option, help="number of random poses (50)")
    p.add_argument("--plan", help="plan CSV of jaxcal design poses: measure at its poses instead")
    p.add_argument("--seed", type=seed_option, default=0, help="PRNG seed (0)")
    p.add_argument("--out", required=True, help="measurement CSV to write")
    p.add_argument("--truth", required=True, help="JSON file for the true parameters")
    p.add_argument("--length-error", type=float, default=1e-4, help="std of length errors, m (1e-4)")
    p.add_argument("--angle-error", type=float, default=1e-3, help="std of angle errors, rad (1e-3)")
    p.add_argument("--position-std", type=float, help="measurement noise std, m (5e-6)")
    p.add_argument("--orientation-std", type=float, help="measurement noise std, rad (2e-5)")
    frame_options(p, "simulate")
    p.add_argument("--blunders", type=count_option, default=0,
                   help="rows whose measured position jumps by --blunder-size in a random direction (0)")
    p.add_argument("--blunder-size", type=float, default=1e-3, help="size of a blunder, m (1e-3)")
    p.add_argument("--measurement", help=MEASUREMENT_HELP + "; written in the file's '# measurement:' line, its "
                   "unknowns drawn with the geometry's errors and recorded in --truth")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")

    p = command(
        "calibrate", "identify the geometric parameters from a measurement CSV",
        "Identify the geometric parameters from a measurement CSV.\n\n" + MEASUREMENT_FORMAT, raw=True,
    )
    p.add_argument("measurements", help="measurement CSV")
    model_option(p)
    p.add_argument("--method", choices=tuple(METHODS), default=DEFAULT_METHOD, help=f"({DEFAULT_METHOD})")
    p.add_argument("--param", default="auto", help="'auto' or the ridge mu / TSVD rank k (auto)")
    p.add_argument("--rule", choices=RULES, help=f"how --param auto chooses ({DEFAULT_RULE})")
    p.add_argument("--base", choices=IDENTIFIED_SETS, default="complete",
                   help="identify the 6-DOF base set of the complete model, or the base set of "
                   "the measurement used (complete)")
    p.add_argument("--second-stage", choices=("auto", "off"), default="auto",
                   help="auto: where the nominal geometry hides parameters a real machine shows (the tracker), a "
                   "second stage on the generic base set from the first stage's result; off: the base set only (auto)")
    p.add_argument("--robust", choices=tuple(ROBUST_LOSSES),
                   help="robust identification against blunders: poses re-weighted by their residuals "
                   "(IRLS); result.json lists the down-weighted rows under 'outliers'")
    p.add_argument("--robust-scale", choices=ROBUST_SCALES,
                   help="scale of the standardised residuals: their median (mad) or the stated noise std (mad)")
    p.add_argument("--prior", help="JSON of parameter tolerances (std), a prior towards the nominal (MAP; "
                   "use with --method ls): {\"default\": {\"m\": \"0.1 mm\", \"rad\": \"1 mrad\"}, "
                   "\"kinds\": {...}, \"parameters\": {...}}")
    p.add_argument("--max-iterations", type=count_option,
                   help=f"({DEFAULT_MAX_ITERATIONS}; with --robust {ROBUST_MAX_ITERATIONS})")
    p.add_argument("--measurement", help=MEASUREMENT_HELP + "; for a file without a '# measurement:' line (one "
                   "that has it must agree)")
    p.add_argument("--position-std", type=float, help="noise std for weighting, m (file or 5e-6)")
    p.add_argument("--orientation-std", type=float, help="noise std, rad (file or 2e-5)")
    p.add_argument("--out", required=True, help="result JSON to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")

    p = command("evaluate", "output errors before and after calibration over the output range")
    model_option(p)
    p.add_argument("--params", required=True, help="result.json of jaxcal calibrate")
    p.add_argument("--truth", help="truth.json of jaxcal simulate: the errors over the output range")
    p.add_argument("--measurements", metavar="HELD.csv",
                   help="instead of --truth: a measurement file the calibration did not use (held-out poses), "
                   "whose residuals before and after calibration are reported")
    p.add_argument("--points-per-axis", type=count_option, default=7, help="target grid size per axis (7)")
    p.add_argument("--align", action="store_true",
                   help="also the errors after the best rigid motion of the achieved onto the target tool points "
                   "(what a part set-up leaves); the measure for a result from instrument-frame data")
    p = command("compensate", "actuator commands that bring the calibrated machine to targets")
    model_option(p)
    p.add_argument("--params", required=True, help="result.json of jaxcal calibrate")
    p.add_argument("--targets", required=True, help="CSV of target task coordinates, e.g. z[mm],alpha[deg],beta[deg]")
    p.add_argument("--out", required=True, help="commands CSV to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")

    p = command("export", "a compensation table: the calibrated commands over a regular grid of the output "
                "range, and its interpolation error")
    model_option(p)
    p.add_argument("--params", required=True, help="result.json of jaxcal calibrate")
    p.add_argument("--grid", required=True, help="points per task coordinate: G, or G1,G2,... (each >= 2)")
    p.add_argument("--out", required=True, help="table CSV to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")

    _design_commands.add_parsers(command, model_option)

    p = command("reproduce", "reproduce the reference study: tables, figures and report.md")
    p.add_argument("--out", default="reproduction", help="output directory (reproduction)")
    p.add_argument("--quick", action="store_true", help="a small run (tests, a first look)")
    p.add_argument("--trials", type=count_option, default=None,
                   help="realisations the findings are judged over (24; --quick: 8; 0: none)")
    p.add_argument("--model", action="append",
                   help="a model to study, built-in or path/to/robot.py:ClassName or package.module:ClassName "
                   "(repeatable; default: the reference study's 3prs and ru-pus-prs)")
    p.add_argument("--force", action="store_true",
                   help="replace a non-empty output directory (an earlier run) as a whole")
    return parser


_COMMANDS = {
    "models": _model_commands.models,
    "params": _model_commands.params,
    "fk": _model_commands.fk,
    "identifiability": _model_commands.identifiability,
    "simulate": _simulate_command.simulate,
    "calibrate": _calibration_commands.calibrate,
    "evaluate": _calibration_commands.evaluate,
    "compensate": _calibration_commands.compensate,
    "export": _calibration_commands.export,
    "reproduce": _study_commands.reproduce,
    "design": _design_commands.design,
}


#: ``JAXCAL_CACHE_DIR`` values that switch the persistent compilation cache off.
CACHE_OFF = ("", "0", "off", "none")


def default_cache_directory() -> str:
    """Where the ``jaxcal`` command keeps its compiled programs unless ``JAXCAL_CACHE_DIR``
    says otherwise: ``$XDG_CACHE_HOME/jaxcal/xla`` (``~/.cache/jaxcal/xla``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxcal", "xla")


def _configure_process() -> None:
    """The process-wide settings of a ``jaxcal`` run (see :func:`jaxcal.configure`) and JAX's
    persistent compilation cache: in ``JAXCAL_CACHE_DIR`` when that is set (off for one of
    :data:`CACHE_OFF`), in :func:`default_cache_directory` otherwise, so that a second run
    loads its programs instead of compiling them (most of a first run's time). The directory
    grows by what new programs a run compiles (``jaxcal reproduce``: about 20 MB) and is
    never pruned: delete it at will."""
    import jaxcal

    jaxcal.internal.limit_threads()
    jaxcal.configure()
    chosen = os.environ.get("JAXCAL_CACHE_DIR")
    if chosen is not None and chosen.strip().lower() in CACHE_OFF:
        return
    directory = chosen if chosen is not None else default_cache_directory()
    try:
        jaxcal.internal.enable_compilation_cache(directory)
    except OSError as error:
        # A cache that cannot be made costs compile time, not the run.
        print(f"warning: no compilation cache ({directory}: {error.strerror or error}); "
              "set JAXCAL_CACHE_DIR to a writable directory, or to 'off'", file=sys.stderr)


_NOT_INSTALLED = object()


def _interrupted(command: str, written_before: int = 0) -> None:
    """Remove what was being written and say, in one line, what the run had already written
    (the files after the first ``written_before`` of this process's, which earlier runs in the
    same process wrote)."""
    from ..io.files import completed_output, discard_partial_output

    discard_partial_output()
    written = completed_output()[written_before:]
    done = f"wrote {', '.join(written)} before it; nothing else was written" if written else "nothing was written"
    sys.stderr.write(f"jaxcal {command}: interrupted; {done}\n")
    sys.stderr.flush()


def _exit_on_sigint(command: str, written_before: int = 0):
    """A SIGINT handler that ends the process at once with status 130. A ``KeyboardInterrupt``
    is not enough: JAX's garbage-collection callback swallows one raised inside it ("Exception
    ignored in _xla_gc_callback"), the run then goes on and writes its output, and an interrupt
    during an XLA compilation left the interpreter crashing at exit (SIGSEGV, LLVM abort)."""

    def handler(signum, frame):
        _interrupted(command, written_before)
        os._exit(EXIT_INTERRUPTED)

    return handler


def _user_model_files(args) -> frozenset:
    """The files of the user's model this command runs (``--model`` of their own), if any."""
    model = getattr(args, "model", None)
    if not (isinstance(model, str) and ":" in model):
        return frozenset()
    files = set(loaded_model_files("model"))
    module = sys.modules.get(model.rpartition(":")[0])  # package.module:ClassName
    if getattr(module, "__file__", None):
        files.add(os.path.abspath(module.__file__))
    return frozenset(files)


def _broken_user_model(args):
    """Where ``--model`` is the user's and a command failed inside jaxcal: what the quick
    contract check (:func:`jaxcal.testing.check_manipulator_shapes`) finds wrong with the
    model (a method returning the wrong shape, say), or None."""
    if ":" not in str(getattr(args, "model", "")):
        return None
    from .. import get_model
    from ..testing import ManipulatorContractError, check_manipulator_shapes

    try:
        check_manipulator_shapes(get_model(args.model))
    except ManipulatorContractError as problem:
        return str(problem).split(": ", 1)[-1]
    except Exception:  # noqa: BLE001 - the model cannot even be built: the original error stands
        return None
    return None


#: The options that name files a command writes (and ``--truth`` of ``simulate``); every other
#: option or argument naming an existing file is one of its inputs.
_OUTPUT_OPTIONS = ("out", "clean_out", "holdout_out", "plot")


def _existing_files(value):
    """The existing files an argument names: a path, a ``path.py:name`` reference, or a list."""
    values = value if isinstance(value, (list, tuple)) else [value]
    found = []
    for item in values:
        if not isinstance(item, (str, os.PathLike)):
            continue
        text = os.fspath(item)
        for candidate in (text, text.rsplit(":", 1)[0] if ":" in text else ""):
            if candidate and os.path.isfile(candidate):
                found.append(candidate)
                break
    return found


def _check_noise_options(args) -> None:
    """A measurement's noise std, wherever a command takes one, is positive and finite: its
    inverse weights the rows (named by the option, before anything runs)."""
    for option, unit in (("position_std", "m"), ("orientation_std", "rad")):
        value = getattr(args, option, None)
        if value is not None and not 0 < value < float("inf"):
            raise JaxcalInputError(f"--{option.replace('_', '-')} must be a positive number ({unit}), got {value!r}")


def _refuse_inputs_as_outputs(args) -> None:
    """Refuse an output path that is one of the command's own inputs (the same file, links
    resolved), ``--force`` or not: an input is never overwritten."""
    names = [n for n in _OUTPUT_OPTIONS if getattr(args, n, None)]
    if args.command == "simulate" and getattr(args, "truth", None):
        names.append("truth")
    inputs = [(n, path) for n, value in vars(args).items() if n not in names for path in _existing_files(value)]
    for name in names:
        output = os.fspath(getattr(args, name))
        if not os.path.exists(output):
            continue
        for given, path in inputs:
            if os.path.samefile(output, path):
                raise JaxcalInputError(
                    f"cannot write {output} (--{name.replace('_', '-')}): it is the input given as "
                    f"{given.replace('_', '-')} ({path}); choose another output path"
                )


def main(argv=None) -> int:
    """Run ``jaxcal ARGV`` and return its exit status (see the module docstring)."""
    args = build_parser().parse_args(argv)
    from ..io.files import completed_output

    written_before = len(completed_output())  # an earlier run in this process wrote those
    previous = _NOT_INSTALLED
    try:
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # a background job ignores it
            previous = signal.signal(signal.SIGINT, _exit_on_sigint(args.command, written_before))
    except ValueError:  # not the main thread: Ctrl-C stays a KeyboardInterrupt
        pass
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            _check_noise_options(args)
            _refuse_inputs_as_outputs(args)
            _configure_process()
            _COMMANDS[args.command](args)
    except JaxcalInputError as error:
        print(f"jaxcal {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ComputationFailed, JaxcalError) as error:  # a jaxcal computation that failed (input errors above)
        print(f"jaxcal {args.command}: failed: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        _interrupted(args.command, written_before)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # stdout closed by the reader (``| head``): stop quietly
        try:  # no second error when Python flushes stdout at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return EXIT_BROKEN_PIPE
    except Exception as error:  # noqa: BLE001 - a bug: shown, with the line asking to report it
        files = _user_model_files(args)
        message = describe_model_error(error, files) or _broken_user_model(args)
        if message is not None:  # the user's model is broken: theirs to fix, not a bug of jaxcal's
            sys.stderr.write(user_traceback(error, files))  # their frames only: what they need
            print(f"jaxcal {args.command}: error: model {args.model!r}: {message}", file=sys.stderr)
            return EXIT_BAD_INPUT
        traceback.print_exc()
        print(f"jaxcal {args.command}: internal error (a bug in jaxcal); please report it with the "
              "command line and the traceback above", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if previous is not _NOT_INSTALLED:
            signal.signal(signal.SIGINT, previous)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
