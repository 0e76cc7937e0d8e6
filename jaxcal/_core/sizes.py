"""Sizes checked before anything is allocated: the memory a computation may plan for, and
estimates of what the size-setting options imply.

The limit follows the machine: half of the memory the kernel reports available
(``MemAvailable`` in ``/proc/meminfo``; where there is none, half the physical memory), and no
more than half the process's address-space limit (``RLIMIT_AS``) where one is set. The other
half is left to JAX's buffers, XLA's compilation and the rest of the process. The
``JAXCAL_MEMORY_LIMIT`` environment variable (bytes, or with a unit: ``8GB``, ``512MiB``) sets
it instead.

The estimates come from XLA's own memory analysis of jaxcal's programs (arguments, outputs and
temporaries), measured per item (pose, target) on the built-in models at 1000 and 4000 items,
with a margin (below): ``python -m benchmarks.sizes`` measures them again.
"""

import os
import re

from .errors import JaxcalInputError

_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
          "KIB": 2**10, "MIB": 2**20, "GIB": 2**30, "TIB": 2**40}


def parse_bytes(text: str) -> int:
    """``"8GB"``, ``"512 MiB"``, ``"1e9"`` as a number of bytes; :class:`jaxcal.JaxcalInputError`
    otherwise."""
    match = re.fullmatch(r"\s*([0-9.eE+]+)\s*([A-Za-z]*)\s*", str(text))
    unit = match.group(2).upper() if match else None
    try:
        value = float(match.group(1)) if match else float("nan")
    except ValueError:
        value = float("nan")
    if unit not in _UNITS or not value > 0 or value == float("inf"):
        raise JaxcalInputError(f"a memory size is a positive number of bytes, optionally with a unit "
                               f"(B, KB, MB, GB, TB, KiB, MiB, GiB, TiB), got {text!r}")
    return int(value * _UNITS[unit])


def format_bytes(count: float) -> str:
    """``count`` bytes in the largest unit (decimal) that keeps it >= 1: ``"93.7 GB"``."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if count >= size:
            return f"{count / size:.3g} {unit}"
    return f"{int(count)} B"


def _available_memory() -> int:
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 8 * 2**30  # a machine that says nothing: assume a small one


def memory_limit() -> int:
    """The bytes one computation may plan for (see the module docstring)."""
    given = os.environ.get("JAXCAL_MEMORY_LIMIT")
    if given:
        return parse_bytes(given)
    limit = _available_memory() // 2
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            limit = min(limit, soft // 2)
    except (ImportError, ValueError, OSError):
        pass
    return limit


def check_memory(estimate: float, what: str, advice: str) -> None:
    """Refuse ``what`` (``"500000 poses of 3prs"``) when its estimate (bytes) exceeds
    :func:`memory_limit`: one line with the estimate, the limit and ``advice`` (the option to
    change)."""
    limit = memory_limit()
    if estimate > limit:
        source = ("JAXCAL_MEMORY_LIMIT" if os.environ.get("JAXCAL_MEMORY_LIMIT")
                  else "half its available memory; JAXCAL_MEMORY_LIMIT sets another")
        raise JaxcalInputError(
            f"{what} would need about {format_bytes(estimate)} of memory, more than the {format_bytes(limit)} "
            f"this machine allows one computation ({source}): {advice}"
        )


#: Bytes per pose (or target) of a batch of kinematics: inverse and forward kinematics and the
#: errors between them, as ``jaxcal evaluate`` and ``jaxcal simulate`` compute them. XLA's
#: analysis measured 2.5 / 2.7 / 4.4 kB on the 3-PRS, the tracker and the hexapod; this is the
#: hexapod's doubled, scaled with the square of a model's configuration and actuator count.
KINEMATICS_BYTES_PER_POSE = 9_000
#: Bytes per pose of an identification Jacobian, per entry (dof x columns) of its output:
#: measured 4.0 / 8.4 / 11.4 times the output's 8 bytes on the 3-PRS, the tracker and the
#: hexapod; this is the largest rounded up.
JACOBIAN_BYTES_PER_ENTRY = 8 * 12


def _scale(manipulator) -> float:
    return max(1.0, ((manipulator.n_configuration + manipulator.n_actuators) / 12.0) ** 2)


def kinematics_bytes(manipulator, count: int) -> float:
    """Estimated bytes of a batch of ``count`` kinematic evaluations of ``manipulator``."""
    return float(count) * KINEMATICS_BYTES_PER_POSE * _scale(manipulator)


def jacobian_bytes(manipulator, count: int, dof: int, n_columns: int) -> float:
    """Estimated bytes of an identification Jacobian of ``count`` poses: its kinematics and its
    (count, dof, n_columns) derivatives with their temporaries."""
    return kinematics_bytes(manipulator, count) + float(count) * dof * n_columns * JACOBIAN_BYTES_PER_ENTRY
