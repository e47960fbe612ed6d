"""The current figures as one table, generated from the runs' `metrics.json`: the README's results block
(`shape-edit results`), the ladder's table (experiments/ladder.py) and the sweep's share the measures below.

Every latent figure here is taken through the paper's projection with the trained encoders only (no decoder fit,
no symmetry filter); the editor's inference-time options have rows of their own, and a figure a design choice
makes true by construction is marked so.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from geometry.io import atomic_write_bytes

README_BEGIN = "<!-- results-table:begin -->"
README_END = "<!-- results-table:end -->"


def _num(metrics: dict, key: str) -> float | None:
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        return None
    return float(value)


def _fmt(metrics: dict, key: str, fmt: str = "{:.2f}") -> str:
    value = _num(metrics, key)
    return "n/a" if value is None else fmt.format(value)


def _with_se(key: str, fmt: str = "{:.2f}") -> Callable[[dict], str]:
    def cell(m: dict) -> str:
        value, se = _num(m, f"{key}_mean"), _num(m, f"{key}_se")
        if value is None:
            return "n/a"
        return fmt.format(value) + (f" ± {fmt.format(se)}" if se is not None else "")

    return cell


def _pair(a: str, b: str, fmt: str = "{:.2f}") -> Callable[[dict], str]:
    return lambda m: f"{_fmt(m, a, fmt)} / {_fmt(m, b, fmt)}"


def _gap(key: str, fmt: str = "{:+.3f}") -> Callable[[dict], str]:
    return lambda m: f"{_fmt(m, key, fmt)} ± {_fmt(m, key + '_se', '{:.3f}')}"


def _surface(m: dict) -> str:
    cell = _fmt(m, "surface_follows_median")
    return cell + " (by construction)" if m.get("surface_follows_by_construction") else cell


def _leg_iou(m: dict) -> str:
    return _fmt(m, "recon_iou_leg") if "recon_iou_leg" in m else "-"


@dataclass(frozen=True)
class Measure:
    """One row of the tables: what it is, how a run's metrics give its cell, and the paper's figure or the
    target it is read against."""

    label: str
    cell: Callable[[dict], str]
    reference: str = ""


#: The measures of the results, ladder and sweep tables, in order.
MEASURES: tuple[Measure, ...] = (
    Measure("autoencoder steps", lambda m: str(m.get("autoencoder_steps", "n/a"))),
    Measure(
        "Chamfer x100, held out (mean) / nearest-shape retrieval",
        _pair("recon_chamfer_x100", "retrieval_chamfer_x100"),
        "below retrieval",
    ),
    Measure("chair leg IoU", _leg_iou, ">= 0.5"),
    Measure("toward a shape: share of a 0.3 move to another's handles kept", _with_se("toward_shape_kept"), ">= 0.8"),
    Measure("off the manifold: handle noise U[-0.03, 0.03] left", _with_se("handle_noise_left"), "<= 0.5"),
    Measure("SDF noise U[-0.03, 0.03] left (mean)", lambda m: _fmt(m, "noise_left_mean", "{:.1%}"), "paper 59.5%"),
    Measure(
        "edit lost, most / least unique (paper's measure, means)",
        _pair("unique_edit_lost_mean", "common_edit_lost_mean", "{:.1%}"),
        "paper 75% / 58%",
    ),
    Measure("... most minus least unique lost (± s.e.)", _gap("uniqueness_lost_gap"), "> 2 s.e."),
    Measure(
        "learned propagation: full 0.2 edit kept / mirrored handle",
        _pair("full_edit_kept_median", "full_edit_mirror_ratio_median"),
        ">= 0.6 / >= 0.5",
    ),
    Measure(
        "asymmetric input (x > 0 stretched 15%): stretched tip / other tip",
        _pair("asymmetric_stretched_tip", "asymmetric_other_tip"),
        ">= 0.8 / <= 0.2",
    ),
    Measure("surface follows a handle moved 0.15", _surface),
    Measure(
        "editor with fit (10 steps): full edit kept / mirrored",
        _pair("full_edit_with_fit_kept_median", "full_edit_with_fit_mirror_ratio_median"),
        "an option, not learned",
    ),
    Measure(
        "editor with mirror: full edit kept / mirrored",
        _pair("full_edit_with_mirror_kept_median", "full_edit_with_mirror_mirror_ratio_median"),
        "an option; mirrored by construction",
    ),
    Measure(
        "COV % / MMD x100 (rescaled)",
        lambda m: f"{_fmt(m, 'cov_percent', '{:.1f}')} / {_fmt(m, 'mmd_x100_rescaled')}",
        "paper chairs 52.3 / 4.20",
    ),
    Measure(
        "segmentation accuracy",
        lambda m: _fmt(m, "segmentation_accuracy", "{:.1%}"),
        "paper airplane 67.5%, chair 65.7%",
    ),
)


#: Per-shape (or per-draw) measures two runs evaluated with the same seed share, for paired differences:
#: (label, details key, row filter, value key, row identity keys); identity () pairs a list of plain numbers by
#: position (the evaluation's seeded draws, the same in both runs).
PAIRED_MEASURES: tuple[tuple[str, str, Callable[[dict], bool], str, tuple[str, ...]], ...] = (
    ("Chamfer x100", "per_shape", lambda r: True, "recon", ("shape",)),
    ("toward a shape kept", "editability_rows", lambda r: "toward_shape_kept" in r, "toward_shape_kept", ("shape",)),
    ("handle noise left", "editability_rows", lambda r: "handle_noise_left" in r, "handle_noise_left", ("shape",)),
    ("SDF noise left", "noise_left_values", lambda r: True, "", ()),
    ("random shift kept", "edit_draws", lambda r: True, "kept", ("shape", "seed")),
    ("edit lost, uniqueness groups", "uniqueness_rows", lambda r: True, "edit_lost", ("group", "rank", "shape")),
    ("full edit kept", "editability_rows", lambda r: r.get("edit") == "learned", "kept", ("shape",)),
    ("mirrored handle", "editability_rows", lambda r: r.get("edit") == "learned", "mirror_ratio", ("shape",)),
)


def _details(run: Path) -> dict:
    path = Path(run) / "evaluate" / "details.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _keyed(rows: list, keep: Callable[[dict], bool], value: str, identity: tuple[str, ...]) -> dict:
    """{identity: value} of a details list (by position for a list of plain numbers)."""
    if not identity:
        return dict(enumerate(rows))
    return {tuple(r.get(k) for k in identity): r.get(value) for r in rows if keep(r)}


def paired_effects(run: Path, reference: Path) -> dict[str, tuple[float, float, int]]:
    """{label: (mean of run - reference, its standard error, pairs)} over the rows both runs evaluated alike
    (PAIRED_MEASURES; finite values only); a measure either run lacks is left out."""
    mine, theirs = _details(run), _details(reference)
    out = {}
    for label, key, keep, value, identity in PAIRED_MEASURES:
        a = _keyed(mine.get(key, []), keep, value, identity)
        b = _keyed(theirs.get(key, []), keep, value, identity)
        diffs = [
            a[k] - b[k]
            for k in a.keys() & b.keys()
            if isinstance(a[k], (int, float))
            and isinstance(b[k], (int, float))
            and math.isfinite(a[k])
            and math.isfinite(b[k])
        ]
        if len(diffs) >= 2:
            mean = sum(diffs) / len(diffs)
            var = sum((d - mean) ** 2 for d in diffs) / (len(diffs) - 1)
            out[label] = (mean, math.sqrt(var / len(diffs)), len(diffs))
    return out


EFFECT_LABELS = [m[0] for m in PAIRED_MEASURES]


def effect_cells(run: Path, reference: Path) -> dict[str, str]:
    """{label: "mean ± s.e."} of `paired_effects` (bold where the mean exceeds two standard errors)."""
    cells = {}
    for label, (mean, se, _) in paired_effects(run, reference).items():
        text = f"{mean:+.3f} ± {se:.3f}"
        cells[label] = f"**{text}**" if abs(mean) > 2 * se else text
    return cells


def effects_lines(rows: Sequence[tuple[str, dict]]) -> str:
    """A Markdown table of (run title, {label: cell}) rows over EFFECT_LABELS ("n/a" where a cell is missing)."""
    lines = ["| run | " + " | ".join(EFFECT_LABELS) + " |", "|" + "---|" * (len(EFFECT_LABELS) + 1)]
    lines += [
        "| " + " | ".join([title, *[cells.get(lb, "n/a") for lb in EFFECT_LABELS]]) + " |" for title, cells in rows
    ]
    return "\n".join(lines)


def effects_table(pairs: Sequence[tuple[RunFigures, RunFigures]]) -> str:
    """A Markdown table of each (run, reference) pair's paired effect, run minus reference (± s.e.; bold where it
    exceeds two standard errors)."""
    return effects_lines([(run.title, effect_cells(run.path, reference.path)) for run, reference in pairs])


@dataclass
class RunFigures:
    """A finished run's figures: its folder, a column title, its metrics (with the autoencoder's step count)
    and where they were computed."""

    path: Path
    title: str
    metrics: dict

    @property
    def environment(self) -> dict:
        return self.metrics.get("environment") or {}


def load_run(path: str | Path, title: str | None = None) -> RunFigures:
    """A run folder's `metrics.json` (FileNotFoundError naming it when the evaluation has not run) and its
    autoencoder's steps (`autoencoder/stage_times.json`)."""
    path = Path(path)
    metrics_file = path / "metrics.json"
    if not metrics_file.is_file():
        raise FileNotFoundError(f"{metrics_file} missing: the run {path} has not finished its evaluate stage")
    metrics = json.loads(metrics_file.read_text())
    times = path / "autoencoder" / "stage_times.json"
    if times.is_file():
        metrics["autoencoder_steps"] = json.loads(times.read_text()).get("steps")
    return RunFigures(path, title or path.name, metrics)


@dataclass(frozen=True)
class KeptColumn:
    """A column of an earlier results block whose run folder is not present: its cells by measure label and
    its provenance line, carried over as they stand."""

    title: str
    cells: dict
    provenance: str

    def cell(self, measure: Measure) -> str:
        return self.cells.get(measure.label, "n/a")


def _cell(column: RunFigures | KeptColumn, measure: Measure) -> str:
    return column.cell(measure) if isinstance(column, KeptColumn) else measure.cell(column.metrics)


def measure_table(
    runs: Sequence[RunFigures | KeptColumn],
    measures: Sequence[Measure] = MEASURES,
    reference_title: str = "paper / target",
) -> str:
    """A Markdown table: one row per measure, one column per run, then the reference column."""
    header = ["measure", *[r.title for r in runs], reference_title]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for measure in measures:
        lines.append("| " + " | ".join([measure.label, *[_cell(r, measure) for r in runs], measure.reference]) + " |")
    return "\n".join(lines)


KEPT_NOTE = " (kept from the earlier table; the run folder is not present)"


def provenance(runs: Sequence[RunFigures | KeptColumn]) -> str:
    """One line per run: where and when its figures were computed."""
    lines = []
    for r in runs:
        if isinstance(r, KeptColumn):
            lines.append(r.provenance if r.provenance.endswith(KEPT_NOTE) else r.provenance + KEPT_NOTE)
            continue
        env = r.environment
        where = (
            f"{env.get('cpu', 'unknown CPU')} ({env.get('cpu_kind', '?')}, {env.get('cores', '?')} cores)"
            if env
            else "machine not recorded"
        )
        lines.append(f"- {r.title}: `{r.path}`, {where}, commit {env.get('commit', '?')}, {env.get('date', '?')}")
    return "\n".join(lines)


def kept_columns(text: str) -> dict[str, KeptColumn]:
    """{column title: KeptColumn} of the first table of `text` written by `measure_table` (its run columns) and
    the provenance lines that follow it; {} for a text without a table."""
    lines = text.splitlines()
    first = next((n for n, line in enumerate(lines) if line.startswith("|")), None)
    if first is None:
        return {}
    last = next((n for n in range(first, len(lines)) if not lines[n].startswith("|")), len(lines))
    split = lambda line: [c.strip() for c in line.strip().strip("|").split("|")]  # noqa: E731
    titles = split(lines[first])[1:-1]
    cells: dict[str, dict[str, str]] = {t: {} for t in titles}
    for line in lines[first + 2 : last]:
        row = split(line)
        if len(row) == len(titles) + 2:
            for title, cell in zip(titles, row[1:-1]):
                cells[title][row[0]] = cell
    after = lines[last:]
    found = {t: next((line for line in after if line.startswith(f"- {t}: ")), None) for t in titles}
    return {t: KeptColumn(t, cells[t], found[t] or f"- {t}: machine not recorded") for t in titles}


#: The README's results table: (run folder, column title) of the default and the faithful presets.
README_RUNS = (
    ("runs/airplanes", "airplanes, cpu"),
    ("runs/airplanes-paper", "airplanes, paper-small"),
    ("runs/chairs", "chairs, cpu"),
    ("runs/chairs-paper", "chairs, paper-small"),
)


def results_block(runs: Sequence[RunFigures | KeptColumn], command: str) -> str:
    """The README block: the table, where each column was computed and the command that regenerates it."""
    return "\n".join(
        [measure_table(runs), "", provenance(runs), "", f"Generated by `{command}` from each run's `metrics.json`."]
    )


def _block_pattern() -> re.Pattern:
    return re.compile(re.escape(README_BEGIN) + r"\n?(.*?)\n?" + re.escape(README_END), re.S)


def write_readme_block(readme: Path, block: str) -> None:
    """Replace the text between README_BEGIN and README_END of `readme` (atomically); ValueError naming the
    file when the markers are missing."""
    text = readme.read_text()
    pattern = _block_pattern()
    if not pattern.search(text):
        raise ValueError(f"{readme}: no {README_BEGIN} ... {README_END} block to fill")
    atomic_write_bytes(readme, pattern.sub(lambda _: f"{README_BEGIN}\n{block}\n{README_END}", text).encode())


def update_results(
    readme: str | Path = "README.md", runs: Sequence[tuple[str, str]] = README_RUNS, console=None
) -> str:
    """Fill the README's results block from the runs that have finished; a run whose folder holds no finished
    evaluation keeps the column the block had for it (its cells and provenance, marked as kept), and is left out
    when the block had none."""
    readme = Path(readme)
    match = _block_pattern().search(readme.read_text()) if readme.is_file() else None
    earlier = kept_columns(match.group(1)) if match else {}
    columns: list[RunFigures | KeptColumn] = []
    found = 0
    for path, title in runs:
        try:
            columns.append(load_run(path, title))
            found += 1
        except FileNotFoundError as exc:
            kept = earlier.get(title)
            if kept is not None:
                columns.append(kept)
            if console is not None:
                console.print(f"results: {exc}; its column is " + ("kept as it was" if kept else "left out"))
    if not found:
        raise FileNotFoundError("results: none of the runs has finished: " + ", ".join(p for p, _ in runs))
    block = results_block(columns, "shape-edit results")
    write_readme_block(readme, block)
    return block
