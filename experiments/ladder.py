"""The ladder from the faithful small preset to the cpu preset: one switch per row, every row on the same stages,
seed and step budget, so each departure from the paper is compared with it (docs/experiments/ladder.md).

    shape-edit ladder experiments/airplanes.yaml [key=value ...] [--seeds 0,1] [--rows 0,3,4] [--table-only]

Row 0 is `preset=paper-small`; row i adds the i-th variant of the cpu preset's defaults list
(experiments/configs/presets/cpu.yaml), then the cpu preset's variants for the collection (chairs), so the
last row is the cpu preset. Every row also takes `studies/ladder` (the same steps for every stage whatever a row
costs) and shares the stages its config does not change with the rows before it (`shared_run`, followed down the
chain). Runs land in `<runs_dir>/<name>-ladder[-seed<s>]/<NN>-<variant>/`; the table goes to `ladder.md` there
and, with `--doc`, to a study file with its header (date, commit, CPU, command).
"""

from __future__ import annotations

import datetime
import re
import shlex
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig

from experiments.config import load_config
from experiments.environment import environment
from experiments.presets import compose_preset, ladder
from experiments.results import (
    MEASURES,
    RunFigures,
    effect_cells,
    effects_lines,
    kept_columns,
    load_run,
    measure_table,
    provenance,
)
from experiments.runner import run_experiment
from geometry.io import atomic_write_bytes

#: The study file every ladder row composes last (fixed step budgets).
LADDER_STUDY = "studies/ladder"


def ladder_rows(family: str, preset: str = "cpu") -> list[str]:
    """The rows' config files: the preset's faithful base, each of its variants, then its variants for the
    collection `family`."""
    return ladder(preset) + compose_preset(preset).collections.get(family, [])


def row_slug(index: int, reference: str) -> str:
    """`NN-<last part of the file name>`, the row's run folder name."""
    return f"{index:02d}-{re.sub(r'[^A-Za-z0-9_-]+', '-', reference.rsplit('/', 1)[-1])}"


def ladder_configs(
    yaml_path: str | Path, overrides: Sequence[str] = (), seeds: Sequence[int] = (0,), rows: Sequence[int] | None = None
) -> list[tuple[int, int, DictConfig]]:
    """(row index, seed, config) of every row and seed; `rows` keeps only those indices (the earlier rows'
    folders are still the chain the later ones share stages from)."""
    base = load_config(yaml_path, list(overrides))
    references = ladder_rows(str(base.data.family))
    first, variants = references[0], references[1:]
    if not first.startswith("presets/"):
        raise ValueError(f"the ladder's first row must be a preset, got {first}")
    out = []
    for seed in seeds:
        folder = Path(str(base.runs_dir)) / (f"{base.name}-ladder" + (f"-seed{seed}" if seed != 0 else ""))
        previous: Path | None = None
        for i, reference in enumerate([first, *variants]):
            items = [f"preset={first.split('/', 1)[1]}"] + [f"+{v}" for v in variants[:i]] + [f"+{LADDER_STUDY}"]
            items += list(overrides) + [
                f"runs_dir={folder}",
                f"name={row_slug(i, reference)}",
                f"seed={seed}",
                f"logger.group={folder.name}",
                f"ablation=ladder:{reference}",
            ]
            if previous is not None:
                items.append(f"shared_run={previous.resolve()}")
            cfg = load_config(yaml_path, items)
            previous = folder / row_slug(i, reference)
            if rows is None or i in rows:
                out.append((i, seed, cfg))
    return out


EFFECTS_INTRO = (
    "Each row's switch, paired against the row before it over the held-out shapes and draws both evaluated alike "
    "(row minus the row before, ± s.e.; bold: beyond 2 s.e.):"
)


def _title(row: int, seed: int) -> str:
    return f"{row}{'' if seed == 0 else f' s{seed}'}"


def _row_seed(title: str) -> tuple[int, int] | None:
    match = re.fullmatch(r"(\d+)(?: s(\d+))?", title)
    return (int(match.group(1)), int(match.group(2) or 0)) if match else None


def _kept_effects(text: str) -> dict[str, dict[str, str]]:
    """{column title: {label: cell}} of the effects table of an earlier ladder document."""
    _, _, after = text.partition(EFFECTS_INTRO)
    lines = [line for line in after.strip().splitlines() if line.startswith("|")]
    if len(lines) < 2:
        return {}
    split = lambda line: [c.strip() for c in line.strip().strip("|").split("|")]  # noqa: E731
    labels = split(lines[0])[1:]
    return {row[0]: dict(zip(labels, row[1:])) for row in map(split, lines[2:])}


def ladder_table(
    yaml_path: str | Path, overrides: Sequence[str] = (), seeds: Sequence[int] = (0,), earlier: str = ""
) -> str:
    """The Markdown of every finished row: a row's switch and its figures, one column per row and seed (seed
    columns side by side, so a difference smaller than the seeds' spread shows as such), where each column was
    computed, and each row's paired effect against the row before it. A row whose folder is not here keeps its
    column, provenance and effect from `earlier` (an earlier ladder document), so the ladder can be trained a
    few rows at a time."""
    present: dict[tuple[int, int], RunFigures] = {}
    for i, seed, cfg in ladder_configs(yaml_path, overrides, seeds):
        try:
            present[(i, seed)] = load_run(Path(str(cfg.runs_dir)) / str(cfg.name), _title(i, seed))
        except FileNotFoundError:
            continue
    kept = {
        key: column
        for title, column in kept_columns(earlier).items()
        if (key := _row_seed(title)) is not None and key not in present and key[1] in seeds
    }
    ordered = sorted({**kept, **present}.items())
    columns = [c for _, c in ordered]
    refs = ladder_rows(str(load_config(yaml_path, list(overrides)).data.family))
    legend = "\n".join(
        f"- {i}: {'`preset=' + r.split('/', 1)[1] + '`' if i == 0 else '+ `' + r + '`'}" for i, r in enumerate(refs)
    )
    if not columns:
        return legend + "\n\n(no row has finished yet)"
    # A row trained here is paired with the row before only where that row is here too (else n/a cells: its
    # earlier effect paired its earlier training); a row not here keeps its earlier effect with its column.
    earlier_effects = _kept_effects(earlier)
    effect_rows, unpaired = [], []
    for (i, seed), column in ordered:
        if (i, seed) not in present:
            if column.title in earlier_effects:
                effect_rows.append((column.title, earlier_effects[column.title]))
        elif (i - 1, seed) in present:
            effect_rows.append((column.title, effect_cells(column.path, present[(i - 1, seed)].path)))
        elif i > 0:
            effect_rows.append((column.title, {}))
            unpaired.append(column.title)
    effects = "\n\n" + EFFECTS_INTRO + "\n\n" + effects_lines(effect_rows) if effect_rows else ""
    if unpaired:
        effects += (
            f"\n\nn/a in run {', '.join(unpaired)}: trained here while the row before it is not, so it has "
            "nothing to pair with (its earlier effect paired its earlier training)."
        )
    return (
        legend
        + "\n\n"
        + measure_table(columns, MEASURES)
        + "\n\nWhere each column was computed:\n\n"
        + provenance(columns)
        + effects
    )


def ladder_document(table: str, command: str) -> str:
    """The study file: its header (the date, commit and machine it was written on, the command that reproduces
    it), then the table (each column's own date, commit and machine under it)."""
    env = environment()
    return "\n".join(
        [
            "# The ladder: from the paper's method to the cpu preset, one switch per row",
            f"- Date: {datetime.date.today().isoformat()} (each column's date under the table)",
            f"- Commit: {env['commit']} (each column's commit under the table)",
            f"- Machine: {env['cores']} cores, {env['cpu']} ({env['cpu_kind']}), torch {env['torch']} "
            "(each column's machine under the table)",
            f"- Reproduce: `{command}` (`--rows` trains a few rows at a time; the rows not trained keep their "
            "columns from the earlier file)",
            "",
            "Row 0 is the faithful small preset (`preset=paper-small`: the paper's method, only the sizes changed); each "
            "further row adds one variant of the cpu preset (experiments/configs/presets/cpu.yaml), so the last row is the "
            "cpu preset. Every row trains the same steps per stage (experiments/configs/studies/ladder.yaml) on the same "
            "seed and shares the stages its switch does not change with the row before. Every latent figure is taken "
            "through the paper's projection with the trained encoders only; the editor's options have rows of their "
            "own. Column titles are row numbers (`s1`: the second seed). The paired s.e. is over one training's "
            "held-out shapes and draws; how far a second training of a row lands is in [ladder-spread.md](ladder-spread.md).",
            "",
            table,
            "",
        ]
    )


def run_ladder(
    yaml_path: str | Path,
    overrides: Sequence[str] = (),
    seeds: Sequence[int] = (0,),
    rows: Sequence[int] | None = None,
    table_only: bool = False,
    doc: str | Path | None = None,
    console=None,
) -> str:
    """Train (or resume, or skip) the rows, then write the table to `ladder.md` beside them (and to `doc`); the
    rows not here keep their columns from `doc` (or else that `ladder.md`) as it was."""
    from rich.console import Console

    console = console or Console()
    configs = ladder_configs(yaml_path, overrides, seeds, rows)
    if not table_only:
        for i, seed, cfg in configs:
            console.rule(f"[bold]ladder row {i} (seed {seed}): {cfg.ablation}")
            run_experiment(cfg, console=console)
    base = load_config(yaml_path, list(overrides))
    out = Path(str(base.runs_dir)) / f"{base.name}-ladder" / "ladder.md"
    earlier = next((Path(f).read_text() for f in (doc, out) if f is not None and Path(f).is_file()), "")
    table = ladder_table(yaml_path, overrides, seeds, earlier)
    seeds_arg = f" --seeds {','.join(map(str, seeds))}" if list(seeds) != [0] else ""
    command = f"shape-edit ladder {yaml_path}" + "".join(f" {shlex.quote(o)}" for o in overrides) + seeds_arg
    document = ladder_document(table, command)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, document.encode())
    if doc is not None:
        atomic_write_bytes(Path(doc), document.encode())
    console.print(table)
    console.print(f"ladder table: {out}" + (f" and {doc}" if doc else ""))
    return document
