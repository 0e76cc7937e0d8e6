"""``jaxcal reproduce``: the reference study."""

import shutil
import sys

from .._core.errors import JaxcalInputError
from ._common import emit


def reproduce(args) -> None:
    import time

    from ..io.files import check_output_directory, replace_directory, staging_directory
    from ..study import StudySettings, reproduce

    models = tuple(args.model) if args.model else None
    if args.trials is not None and args.trials < 0:
        raise JaxcalInputError(f"--trials must be >= 0, got {args.trials}")
    check_output_directory(args.out, args.force)
    settings = StudySettings.quick() if args.quick else StudySettings()
    changes = {}
    if args.trials is not None:
        changes["trials"] = args.trials
    if models:
        import jaxcal

        changes["models"] = tuple(jaxcal.get_model(m).name if ":" not in m else m for m in models)
    if changes:
        import dataclasses

        settings = dataclasses.replace(settings, **changes)
    start = time.perf_counter()

    def progress(message):
        print(f"[{time.perf_counter() - start:6.1f} s] {message}", file=sys.stderr, flush=True)

    # The whole run is written beside --out and moved into place at the end: an interrupted or
    # failed run leaves nothing, and --force replaces an earlier run with no stale file of it.
    staging = staging_directory(args.out)
    try:
        result = reproduce(staging, settings, progress)
        replace_directory(staging, args.out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    lines = [f"reproduced the study in {result.seconds:.0f} s; wrote {args.out}/report.md", ""]
    for finding in result.findings:
        lines.append(f"- {finding.claim}: {finding.verdict} (held in {finding.share})")
    emit(args, result.summary, "\n".join(lines))
