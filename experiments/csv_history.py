"""A resumed stage's CSV log kept whole: the rows logged before the interruption, put back after the fit.

Lightning's CSVLogger starts `metrics.csv` afresh when a fit starts, also when it resumes from a checkpoint.
`fit_stage` (`experiments/trainers.py`) stashes the rows logged before the step it resumes from in
`CSV_HISTORY` beside the log and puts them back in front of the resumed fit's rows when the fit ends, so the
report's loss curves show the stage's whole learning curve as if it had run straight.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from geometry.io import atomic_write_bytes

CSV_HISTORY = "metrics-before-resume.csv"  # rows a resumed stage logged before its checkpoint, while it runs on


def _read_csv_rows(path: Path) -> tuple[list[str], list[dict]]:
    if not path.is_file():
        return [], []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def _write_csv_rows(path: Path, fieldnames: list[str], rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fieldnames, restval="")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buffer.getvalue().encode())


def _row_step(row: dict) -> float | None:
    """A CSV row's step, None for a row without one."""
    return None if row.get("step") in (None, "") else float(row["step"])


def _rows_before(rows: list[dict], step: float) -> list[dict]:
    return [r for r in rows if _row_step(r) is not None and _row_step(r) < step]


def stash_csv_history(csv_dir: Path, resumed_from_step: int) -> None:
    """Before a resumed fit: Lightning's CSVLogger deletes `metrics.csv` when it starts, so the rows logged before
    the step the fit resumes from go to `CSV_HISTORY` (with those of earlier interruptions; rows logged after
    that step are replayed by the resumed fit and dropped)."""
    old_fields, old = _read_csv_rows(csv_dir / CSV_HISTORY)
    new_fields, new = _read_csv_rows(csv_dir / "metrics.csv")
    if not new:
        return
    fields = old_fields + [f for f in new_fields if f not in old_fields]
    _write_csv_rows(csv_dir / CSV_HISTORY, fields, _rows_before(old + new, resumed_from_step))


def restore_csv_history(csv_dir: Path) -> None:
    """After a resumed fit: the stashed rows go back in front of the new `metrics.csv`, so the stage's log holds
    its whole learning curve as if it had run straight."""
    old_fields, old = _read_csv_rows(csv_dir / CSV_HISTORY)
    if not old_fields:
        return
    new_fields, new = _read_csv_rows(csv_dir / "metrics.csv")
    first = min((s for s in map(_row_step, new) if s is not None), default=float("inf"))
    fields = old_fields + [f for f in new_fields if f not in old_fields]
    _write_csv_rows(csv_dir / "metrics.csv", fields, _rows_before(old, first) + new)
    (csv_dir / CSV_HISTORY).unlink()
