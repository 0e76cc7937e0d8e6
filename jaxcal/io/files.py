"""Output paths, the atomic writer, and reading text and JSON: every file jaxcal writes goes
through a temporary file beside the target and a rename, so no reader ever sees half a file."""

import json
import math
import os
import stat
import tempfile

import numpy as np

from .._core.errors import JaxcalInputError


# Output: paths and the atomic writer.


def _umask() -> int:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    current = os.umask(0o022)  # no reading the umask without setting it, elsewhere
    os.umask(current)
    return current


def _check_parent(path: str) -> str:
    """The directory ``path`` would be written in, refused unless it exists and is writable."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise JaxcalInputError(f"cannot write {path}: no directory {directory}")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise JaxcalInputError(f"cannot write {path}: the directory {directory} is not writable")
    return directory


def check_output_path(path: str, force: bool = False, inputs: tuple = ()) -> None:
    """Refuse, before any computation, an output path that cannot be written: a directory, a
    missing or unwritable directory, an existing file without ``force``, or one of the
    command's ``inputs`` (never overwritten, ``force`` or not)."""
    path = os.fspath(path)
    for given in inputs:
        if os.path.exists(path) and os.path.exists(given) and os.path.samefile(path, given):
            raise JaxcalInputError(f"cannot write {path}: it is the input {os.fspath(given)}")
    if os.path.isdir(path):
        raise JaxcalInputError(f"cannot write {path}: it is a directory")
    if os.path.lexists(path) and not force:
        raise JaxcalInputError(f"{path} exists; pass --force to overwrite it")
    directory = _check_parent(path)
    if os.path.exists(path) and not os.access(path, os.W_OK) and not os.access(directory, os.W_OK):
        raise JaxcalInputError(f"cannot write {path}: permission denied")


def check_output_directory(path: str, force: bool = False) -> None:
    """Refuse, before any computation, an output directory that cannot be written: a file, a
    missing or unwritable parent, or a directory that is not empty without ``force`` (with
    ``force`` it is replaced as a whole: see :func:`replace_directory`)."""
    path = os.fspath(path)
    if os.path.lexists(path) and not os.path.isdir(path):
        raise JaxcalInputError(f"cannot write the directory {path}: it is a file")
    if os.path.isdir(path) and os.listdir(path) and not force:
        raise JaxcalInputError(f"{path} is not empty; pass --force to replace it (and everything in it)")
    _check_parent(path)


def staging_directory(path: str) -> str:
    """A new empty directory beside ``path`` to write a whole output directory into, then
    move into place with :func:`replace_directory`; removed if the run is interrupted."""
    parent = os.path.dirname(os.path.abspath(os.fspath(path)))
    try:
        staging = tempfile.mkdtemp(dir=parent, prefix=".jaxcal-")
    except OSError as error:
        raise JaxcalInputError(f"cannot write {path}: {error.strerror}") from None
    _PARTIAL_OUTPUT.add(staging)
    return staging


def replace_directory(staging: str, path: str) -> None:
    """Move the directory ``staging`` to ``path``, replacing what was there as a whole (no
    file of an earlier run stays beside the new ones)."""
    import shutil

    path = os.fspath(path)
    previous = None
    if os.path.lexists(path):
        previous = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(path)), prefix=".jaxcal-")
        os.rename(path, os.path.join(previous, "old"))
    try:
        os.rename(staging, path)
    except OSError:
        if previous is not None:
            os.rename(os.path.join(previous, "old"), path)
        raise
    finally:
        if previous is not None:
            shutil.rmtree(previous, ignore_errors=True)
    _PARTIAL_OUTPUT.discard(staging)
    _COMPLETED_OUTPUT.append(path)


# What this process has written, for the jaxcal command's interrupt handler alone: it ends the
# process at once (os._exit: JAX swallows a KeyboardInterrupt raised in its callbacks), so no
# `finally` runs, and it removes the temporaries of writes still in progress (which
# write_atomic removes itself on any other exit) and names the files already in place.
_PARTIAL_OUTPUT = set()
_COMPLETED_OUTPUT = []


def completed_output() -> list:
    """The paths this process has written to completion (renamed into place), in order."""
    return list(_COMPLETED_OUTPUT)


def discard_partial_output() -> None:
    """Remove the temporary files (and directories) of writes still in progress: what the
    ``jaxcal`` command does when it is interrupted, so no partial output stays behind."""
    import shutil

    for path in list(_PARTIAL_OUTPUT):
        if os.path.isdir(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            try:
                os.unlink(path)
            except OSError:
                pass
        _PARTIAL_OUTPUT.discard(path)


def write_atomic(path: str, content, force: bool = False) -> None:
    """Write ``content`` (str, as UTF-8, or bytes, or an iterable of str written one after the
    other: a large file streamed) to ``path`` through a temporary file and a rename (see the
    module docstring for modes). Refuses to replace an existing file unless ``force``; raises
    :class:`jaxcal.JaxcalInputError` for a path that cannot be written."""
    path = os.fspath(path)
    check_output_path(path, force)
    mode = stat.S_IMODE(os.stat(path).st_mode) if os.path.exists(path) else 0o666 & ~_umask()
    directory = os.path.dirname(os.path.abspath(path))
    try:
        handle, temporary = tempfile.mkstemp(dir=directory, prefix=".jaxcal-", suffix=".tmp")
    except OSError as error:
        raise JaxcalInputError(f"cannot write {path}: {error.strerror}") from None
    _PARTIAL_OUTPUT.add(temporary)
    try:
        if isinstance(content, (str, bytes, bytearray)):
            pieces = [content]
        else:
            pieces = content
        with os.fdopen(handle, "wb") as stream:
            for piece in pieces:
                stream.write(piece.encode("utf-8") if isinstance(piece, str) else bytes(piece))
            os.fchmod(stream.fileno(), mode)
        os.replace(temporary, path)
        _COMPLETED_OUTPUT.append(path)
    except OSError as error:  # a full disk, a file system gone read-only, ...
        raise JaxcalInputError(f"cannot write {path}: {error.strerror or error}") from None
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
        _PARTIAL_OUTPUT.discard(temporary)


def _json_safe(value, where: str, non_finite: list):
    if isinstance(value, dict):
        return {k: _json_safe(v, f"{where}.{k}" if where else str(k), non_finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v, f"{where}[{i}]", non_finite) for i, v in enumerate(value)]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        non_finite.append(where)
        return None
    return value


def json_text(payload: dict) -> str:
    """Strict JSON of ``payload``: non-finite numbers become ``null``, listed under
    ``"non_finite_values"``."""
    non_finite = []
    safe = _json_safe(payload, "", non_finite)
    if non_finite:
        safe["non_finite_values"] = non_finite
    return json.dumps(safe, indent=2, allow_nan=False) + "\n"


def write_json(path: str, payload: dict, force: bool = False) -> None:
    write_atomic(path, json_text(payload), force)


# Input: CSV.


def read_text(path: str) -> str:
    try:
        with open(path, "rb") as handle:
            raw = handle.read()
    except IsADirectoryError:
        raise JaxcalInputError(f"cannot read {path}: it is a directory") from None
    except OSError as error:
        raise JaxcalInputError(f"cannot read {path}: {error.strerror}") from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise JaxcalInputError(f"{path}: the file is UTF-16 (it starts with a UTF-16 byte-order mark); save it as UTF-8")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise JaxcalInputError(
            f"{path}: line {line} is not UTF-8 (byte 0x{raw[error.start]:02x}); save the file as UTF-8"
        ) from None


def _unique_keys(pairs):
    """``json.loads``'s object hook: an object whose key appears twice is refused (JSON allows
    it and Python keeps the last, silently)."""
    keys = [key for key, _ in pairs]
    for key in keys:
        if keys.count(key) > 1:
            raise _DuplicateKey(key)
    return dict(pairs)


class _DuplicateKey(ValueError):
    pass


def load_json(path: str):
    text = read_text(path)
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as error:
        raise JaxcalInputError(f"{path}: the key {error.args[0]!r} appears twice in one object") from None
    except json.JSONDecodeError as error:
        raise JaxcalInputError(f"{path} is not valid JSON: {error}") from None
    except (ValueError, RecursionError) as error:  # an integer of over 4300 digits, deep nesting
        raise JaxcalInputError(f"{path} is not a JSON file jaxcal reads: {error}") from None


def finite_number(value) -> bool:
    """A JSON number that is finite as a float: not ``true`` (Python's bool is an int), not an
    integer too large for a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False
