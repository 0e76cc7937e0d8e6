"""CSV tables with units in their headers (``x[mm]``): parsing, unit scales and numeric rows,
checked cell by cell (every problem names its row and column)."""

import csv
import math
from typing import NamedTuple

import numpy as np

from .._core.errors import JaxcalInputError
from .files import read_text


_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}


_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}


def _split_unit(column: str):
    name = column.strip()
    if name.endswith("]") and "[" in name:
        name, unit = name[:-1].split("[", 1)
        return name.strip(), unit.strip()
    return name, None


class _CsvTable(NamedTuple):
    metadata: dict
    header_line: int
    columns: list  # [(name, unit)]
    rows: list  # [(line number, cells)]


def parse_csv(path: str) -> _CsvTable:
    text = read_text(path)
    metadata, rows = {}, []
    for line_number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, sep, value = stripped.lstrip("#").partition(":")
            if sep:
                metadata[key.strip()] = value.strip()
            continue
        if "\x00" in line:
            raise JaxcalInputError(f"{path}: line {line_number} holds a NUL byte: not a text file")
        rows.append((line_number, next(csv.reader([line]))))
    if not rows:
        raise JaxcalInputError(f"{path}: the file is empty (no header, no rows)")
    header_line, header = rows[0]
    if len(header) == 1:
        for delimiter, name in ((";", "semicolons"), ("\t", "tabs")):
            if delimiter in header[0]:
                raise JaxcalInputError(
                    f"{path}: the header (line {header_line}) is separated by {name}; jaxcal reads "
                    "comma-separated files"
                )
    columns = [_split_unit(c) for c in header]
    names = [n for n, _ in columns]
    for i, name in enumerate(names):
        if names.index(name) != i:
            raise JaxcalInputError(f"{path}: column {name!r} appears twice in the header")
    return _CsvTable(metadata, header_line, columns, rows[1:])


def unit_scales(path: str, columns, kinds=None) -> list:
    """SI conversion factor of each column (angles: rad/deg, weight: none, else m/mm);
    ``kinds`` (name: ``"m"`` or ``"rad"``), where given, says which columns are angles."""
    scales = []
    for name, unit in columns:
        if name == "weight":
            table = {}
        elif (kinds.get(name) == "rad") if kinds is not None else name in ("alpha", "beta", "gamma"):
            table = _ANGLE_UNITS
        else:
            table = _LENGTH_UNITS
        if unit is None:
            scales.append(1.0)
        elif unit in table:
            scales.append(table[unit])
        else:
            allowed = " or ".join(f"[{u}]" for u in table) or "no unit"
            raise JaxcalInputError(f"{path}: column {name!r} has unit [{unit}]; use {allowed}")
    return scales


def numeric_rows(path: str, columns, data_rows, scales):
    """(N, n_columns) values in SI units; ragged rows, non-numbers and NaN/inf are refused."""
    names = [n for n, _ in columns]
    if not data_rows:
        raise JaxcalInputError(f"{path}: the header has no rows of data under it")
    values = np.empty((len(data_rows), len(columns)))
    for r, (line_number, row) in enumerate(data_rows, start=1):
        if len(row) != len(columns):
            raise JaxcalInputError(
                f"{path}: row {r} (line {line_number}) has {len(row)} cells, the header has {len(columns)}"
            )
        for c, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                raise JaxcalInputError(
                    f"{path}: row {r} (line {line_number}), column {names[c]!r}: "
                    f"{cell.strip()!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise JaxcalInputError(
                    f"{path}: row {r} (line {line_number}), column {names[c]!r}: "
                    f"{cell.strip()} is not a finite number"
                )
            values[r - 1, c] = value * scales[c]
    return values


def parse_floats(text: str, what: str) -> list:
    """Comma-separated finite numbers, or a clear error naming the entry."""
    values = []
    for i, item in enumerate(text.split(",")):
        try:
            value = float(item)
        except ValueError:
            raise JaxcalInputError(f"{what}: entry {i + 1} ({item.strip()!r}) is not a number") from None
        if not math.isfinite(value):
            raise JaxcalInputError(f"{what}: entry {i + 1} is {item.strip()}, not a finite number")
        values.append(value)
    return values
