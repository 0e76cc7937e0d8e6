"""``jaxcal reproduce``: the reference study."""

import sys

from .._errors import JaxcalInputError
from ._common import emit


def reproduce(args) -> None:
    import time

    from ..study import StudySettings, reproduce

    if args.trials < 0:
        raise JaxcalInputError(f"--trials must be >= 0, got {args.trials}")
    settings = StudySettings.quick(args.trials) if args.quick else StudySettings(trials=args.trials)
    start = time.perf_counter()

    def progress(message):
        print(f"[{time.perf_counter() - start:6.1f} s] {message}", file=sys.stderr, flush=True)

    result = reproduce(args.out, settings, progress)
    lines = [f"reproduced the study in {result.seconds:.0f} s; wrote {args.out}/report.md", ""]
    for finding in result.findings:
        lines.append(f"- {finding.claim}: {finding.verdict}")
    emit(args, result.summary, "\n".join(lines))
