"""Measurement and model files in the formats the field uses.

Readers turn bytes into :class:`app.engine.core.fdata.FrequencyData` (receptance in the
declared units, frequencies in rad/s); writers turn engine objects into bytes or text.
Nothing here knows about the web layer or the database.

* :mod:`app.engine.io.options` -- :class:`ReadOptions` (units, channel map, quantity);
* :mod:`app.engine.io.uff` -- Universal File Format dataset 58 (pyuff);
* :mod:`app.engine.io.matfile` -- MATLAB ``.mat`` (scipy.io, v4 to v7);
* :mod:`app.engine.io.widecsv` -- one row per frequency;
* :mod:`app.engine.io.detect` -- the format from the content, :func:`read_measurement`;
* :mod:`app.engine.io.export` -- models out (``.mat``, python-control, JSON),
  measurements out (UFF 58, long and wide CSV).
"""

from app.engine.io.detect import detect_format, read_measurement
from app.engine.io.options import ReadOptions

__all__ = ["ReadOptions", "detect_format", "read_measurement"]
