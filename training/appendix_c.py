"""Result tables in the layout of the thesis's appendix C (and tables 5.3, 5.4, 6.3, 6.4, 7.3), as Markdown and CSV.

The functions here only arrange numbers; :mod:`training.experiments` produces them. Positional errors are in metres
with six decimals like appendix C; the extra "error distribution" tables give centimetres (mean, median, 95th
percentile) with and without the IK correction (4.1.3). A missing value (a test the collection has no takes for)
is printed as an em dash, like the thesis's empty cells.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

DASH = "—"


def fmt(value, digits: int = 6) -> str:
    """A number with ``digits`` decimals, or a dash for None/NaN; strings pass through."""
    if value is None:
        return DASH
    if isinstance(value, str):
        return value
    if isinstance(value, float) and math.isnan(value):
        return DASH
    if isinstance(value, int):
        return str(value)
    return f"{float(value):.{digits}f}"


@dataclass
class Table:
    """A titled table: ``columns`` (header strings), ``rows`` (lists of cells: numbers, strings or None), an
    optional ``note`` printed under it and the number of decimals for floats."""

    key: str
    title: str
    columns: list[str]
    rows: list[list] = field(default_factory=list)
    note: str = ""
    digits: int = 6

    def cells(self) -> list[list[str]]:
        return [[fmt(c, self.digits) for c in row] for row in self.rows]

    def to_markdown(self) -> str:
        lines = [f"**{self.title}**", "", "| " + " | ".join(self.columns) + " |",
                 "|" + "|".join("---" for _ in self.columns) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in self.cells()]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"

    def write_csv(self, path) -> Path:
        """Raw values (full precision, empty for missing) with the header row."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            for row in self.rows:
                w.writerow(["" if c is None or (isinstance(c, float) and math.isnan(c)) else c for c in row])
        return path


def _mean(values: Iterable) -> float | None:
    vals = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(vals) / len(vals) if vals else None


def ditto(rows: list[list], column: int = 0) -> list[list]:
    """Appendix C prints a repeated value in a column as a ditto mark ("); do the same."""
    out, last = [], object()
    for row in rows:
        row = list(row)
        if row[column] == last:
            row[column] = '"'
        else:
            last = row[column]
        out.append(row)
    return out


# --------------------------------------------------------------------------------------------- experiment 1
def exp1_summary(key: str, title: str, shapes: Sequence[str], set_names: Sequence[str],
                 best_val: dict[tuple[str, str], float], unit: str) -> Table:
    """C.1.1 / C.1.2 (tables 5.3, 5.4): network x data set, the lowest validation error (``unit`` MSE or RMS)."""
    cols = ["Network"] + [f"Lowest validation error ({unit}) {s}" for s in set_names]
    rows = [[shape] + [best_val.get((shape, s)) for s in set_names] for shape in shapes]
    return Table(key, title, cols, rows, digits=4 if unit == "RMS" else 5)


# --------------------------------------------------------------------------------------------- experiment 2
def user_results(shape: str, rows: list[dict]) -> Table:
    """C.2.1 "User-Specific/Independent <shape> Results": one row per (trained on, testing data).

    ``rows``: dicts with ``trained_on``, ``train_set``, ``test_set``, ``no_ik`` and ``ik`` (mean metres)."""
    cells = [[r["trained_on"], r["train_set"], r["test_set"], r["no_ik"], r["ik"]] for r in rows]
    cells = ditto(ditto(cells, 1), 0)
    return Table(f"c21_results_{shape}", f"User-Specific/Independent {shape} Results",
                 ["Trained on participant", "Training (and validation) data", "Testing data",
                  "Positional error (m) without IK", "Positional error (m) with IK"], cells)


def user_summary(shape: str, rows: list[dict], independent: str = "All") -> Table:
    """C.2.1 "User-Specific/Independent <shape> Summary" (table 6.3): error on the participant's own test set and
    the mean over the other participants; the user-independent network has only the mean over all."""
    by_net: dict[str, list[dict]] = {}
    for r in rows:
        by_net.setdefault(r["trained_on"], []).append(r)
    cells = []
    for net, rs in by_net.items():
        same = [r for r in rs if r["test_user"] == net]
        other = [r for r in rs if r["test_user"] != net]
        if net == independent:
            cells.append([net, None, None, _mean(r["no_ik"] for r in rs), _mean(r["ik"] for r in rs)])
        else:
            cells.append([net, same[0]["no_ik"] if same else None, same[0]["ik"] if same else None,
                          _mean(r["no_ik"] for r in other), _mean(r["ik"] for r in other)])
    return Table(f"c21_summary_{shape}", f"User-Specific/Independent {shape} Summary",
                 ["Trained on participant", "Same participant (m) without IK", "Same participant (m) with IK",
                  "Mean other participants (m) without IK", "Mean other participants (m) with IK"], cells)


def task_results(shape: str, rows: list[dict]) -> Table:
    """C.2.2 "Task-Specific/Independent <shape> Results"."""
    cells = [[r["trained_on"], r["train_set"], r["test_set"], r["no_ik"], r["ik"]] for r in rows]
    cells = ditto(ditto(cells, 1), 0)
    return Table(f"c22_results_{shape}", f"Task-Specific/Independent {shape} Results",
                 ["Trained on task", "Training (and validation) data", "Testing data",
                  "Positional error (m) without IK", "Positional error (m) with IK"], cells)


def task_summary(shape: str, rows: list[dict], test_tasks: Sequence[tuple[str, str]]) -> Table:
    """C.2.2 summary (table 6.4): per training task, the mean error on each testing task.

    ``test_tasks``: (task id, printed name) pairs, e.g. ``[("rand", "random"), ("rot", "rotation")]``."""
    nets = list(dict.fromkeys(r["trained_on"] for r in rows))
    cols = ["Trained on task"]
    for _, label in test_tasks:
        cols += [f"Mean on {label} task (m) without IK", f"Mean on {label} task (m) with IK"]
    cells = []
    for net in nets:
        row = [net]
        for task, _ in test_tasks:
            rs = [r for r in rows if r["trained_on"] == net and r["test_task"] == task]
            row += [_mean(r["no_ik"] for r in rs), _mean(r["ik"] for r in rs)]
        cells.append(row)
    return Table(f"c22_summary_{shape}", f"Task-Specific/Independent {shape} Summary", cols, cells)


# --------------------------------------------------------------------------------------------- experiment 3
def scenario_table(scenario: str, title: str, rows: list[dict]) -> Table:
    """C.3 scenario tables: training data, then the same-session test and the different-session tests.

    ``rows``: dicts with ``train_set``, ``same`` (test set name or None), ``same_no_ik``, ``same_ik``, ``diff``
    (test set name), ``diff_no_ik``, ``diff_ik``."""
    cells = [[scenario, r["train_set"], r.get("same"), r.get("same_no_ik"), r.get("same_ik"), r.get("diff"),
              r.get("diff_no_ik"), r.get("diff_ik")] for r in rows]
    cells = ditto(ditto(cells, 1), 0)
    return Table(f"c3_{scenario}", title,
                 ["Scenario", "Training data", "Same session: testing data", "without IK (m)", "with IK (m)",
                  "Different session: testing data", "without IK (m)", "with IK (m)"], cells)


def scenario_summary(summary: dict[str, dict[str, tuple[float | None, float | None]]]) -> Table:
    """The last table of C.3 (table 7.3): per scenario, mean errors on the same-session rotation task and the
    different-session rotation and high-rotation tasks, without and with IK.

    ``summary[scenario]`` maps ``"same_rot"``, ``"diff_rot"``, ``"diff_highrot"`` to (no IK, IK) means."""
    cols = ["Scenario", "Same session rotation (m) without IK", "with IK",
            "Different session rotation (m) without IK", "with IK",
            "Different session high-rotation (m) without IK", "with IK"]
    cells = []
    for sc, parts in summary.items():
        row = [sc]
        for k in ("same_rot", "diff_rot", "diff_highrot"):
            row += list(parts.get(k, (None, None)))
        cells.append(row)
    return Table("c3_summary", "Experiment 3 summary (table 7.3)", cols, cells)


# ----------------------------------------------------------------------------------------- distributions
def distribution_table(key: str, title: str, rows: list[dict]) -> Table:
    """Per test set: patterns, and mean / median / 95th percentile of the elbow error in cm without and with IK.

    ``rows``: dicts with ``net`` (what was trained on what), ``test_set``, ``n``, ``no_ik`` and ``ik``
    (:func:`armnet.metrics.error_summary` dicts)."""
    cells = []
    for r in rows:
        a, b = r["no_ik"], r["ik"]
        cells.append([r["net"], r["test_set"], int(r["n"]), a["mean_cm"], a["median_cm"], a["p95_cm"],
                      b["mean_cm"], b["median_cm"], b["p95_cm"]])
    return Table(key, title, ["Network (training data)", "Testing data", "Patterns",
                              "Without IK mean (cm)", "median", "p95", "With IK mean (cm)", "median", "p95"],
                 cells, digits=2)


def write_tables(tables: Sequence[Table], folder, markdown_name: str = "tables.md", heading: str = "") -> Path:
    """Every table as ``<key>.csv`` in ``folder`` and all of them in one Markdown file; returns its path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    parts = [heading + "\n"] if heading else []
    for t in tables:
        t.write_csv(folder / f"{t.key}.csv")
        parts.append(t.to_markdown())
    md = folder / markdown_name
    md.write_text("\n".join(parts), encoding="utf-8")
    return md
