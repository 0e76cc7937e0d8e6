"""Files: every format jaxcal reads and writes, and the atomic writer.

- Measurement CSV (:data:`MEASUREMENT_FORMAT`): one pose per row, the actuator inputs and the
  measured components, units in the header (``x[mm]``), read by :func:`read_measurements`
  into a :class:`MeasurementFile`; what the file asks to identify (its frame, an unknown
  measured point, an instrument of its own) by :func:`measurement_setup`. Written by
  :func:`write_measurements`.
- Targets CSV: one column per task coordinate of the model (:func:`read_targets`).
- Parameter JSON: ``truth.json`` (``jaxcal simulate``: ``"parameters"``) and ``result.json``
  (``jaxcal calibrate``: ``"identified_parameters"``), values in SI units by name
  (:func:`read_parameters`, :func:`write_parameters`, :func:`write_result`). JSON has no NaN
  or infinity: a value that is not finite is written as ``null`` and its place listed under
  ``"non_finite_values"``.
- Prior JSON (:data:`PRIOR_FORMAT`): manufacturing tolerances as standard deviations
  (:func:`read_prior`).
- Plan CSV (``jaxcal design poses``): the poses to measure (:func:`read_plan`,
  :func:`write_plan`, :func:`plan_csv`).
- An instrument as one line of text (:func:`parse_measurement`, :func:`measurement_text`), or
  a class of the user's own by name (:func:`get_measurement`).

Every problem with a file raises :class:`jaxcal.JaxcalInputError` naming the line, row or
column. Output files are written to a temporary file beside the target and renamed into place
(:func:`write_atomic`), so no reader ever sees half a file; new files get the mode the umask
gives (0644 under umask 022), a file replaced with ``force`` keeps its mode; input files are
only ever read.
"""

from .files import write_atomic
from .instruments import BUILT_IN, get_measurement, measurement_text, parse_measurement
from .measurement_files import (
    MEASUREMENT_FORMAT,
    MeasurementFile,
    MeasurementSetup,
    measurement_setup,
    read_measurements,
    read_targets,
    write_measurements,
)
from .parameter_files import read_parameters, write_parameters
from .plan_files import plan_csv, read_plan, write_plan
from .prior_files import PRIOR_FORMAT, read_prior
from .results import write_result

__all__ = [
    "BUILT_IN",
    "MEASUREMENT_FORMAT",
    "MeasurementFile",
    "MeasurementSetup",
    "PRIOR_FORMAT",
    "get_measurement",
    "measurement_setup",
    "measurement_text",
    "parse_measurement",
    "plan_csv",
    "read_measurements",
    "read_parameters",
    "read_plan",
    "read_prior",
    "read_targets",
    "write_atomic",
    "write_measurements",
    "write_parameters",
    "write_plan",
    "write_result",
]
