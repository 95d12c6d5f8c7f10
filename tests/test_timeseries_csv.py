"""`simulate --out`'s time series: the column-wise writer gives the bytes of the csv module's row-by-row one."""

import csv
import io

import numpy as np

from flexbeam.cli import TIMESERIES_KEYS, timeseries_csv_rows


def _row_by_row(t, log) -> str:
    """The writer as it was: csv.writer, ``repr(float(v))`` per value, row by row."""
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(["t", *TIMESERIES_KEYS])
    for row in zip(t, *[log[k] for k in TIMESERIES_KEYS]):
        w.writerow([repr(float(v)) for v in row])
    return f.getvalue()


def test_the_column_writer_gives_the_csv_modules_bytes():
    """Random columns of every magnitude, signed zeros, nan and infinities, columns with few
    distinct values (formatted once per bit pattern) and an integer status, over more rows
    than one piece: the same text, character for character."""
    rng = np.random.default_rng(16)
    n = 45_017
    t = np.arange(n) / 5000.0
    log = {k: rng.standard_normal(n) * 10.0 ** rng.integers(-320, 300, n)
           for k in TIMESERIES_KEYS}
    log["u"][:7] = [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1e16]
    log["u_r"] = np.where(rng.random(n) < 0.9, 0.0, rng.standard_normal(n))
    log["u_r"][rng.random(n) < 0.3] = -0.0
    log["target"] = np.repeat([0.0, 0.4, -0.0, 0.1 + 0.2], n // 4 + 1)[:n]
    log["status"] = rng.choice([0, 2, 16, 18], n).astype(np.int64)
    log["V"] = np.float32(rng.standard_normal(n))
    text = "".join(timeseries_csv_rows(t, log, chunk=10_000))
    expected = _row_by_row(t, log)
    assert text.count("\r\n") == n + 1 and "-0.0," in text and ",nan," in text
    assert text == expected
    short = {k: v[:3] for k, v in log.items()}
    assert "".join(timeseries_csv_rows(t[:3], short)) == _row_by_row(t[:3], short)
