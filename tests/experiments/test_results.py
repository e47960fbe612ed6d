"""The results table, the ladder's rows and the paired effects, on hand-made run folders and a real tiny run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.ladder import ladder_configs, ladder_rows, ladder_table, row_slug
from experiments.presets import ladder
from experiments.results import (
    MEASURES,
    README_BEGIN,
    README_END,
    load_run,
    measure_table,
    paired_effects,
    update_results,
    write_readme_block,
)
from experiments.runner import stage_keys
from tests.experiments.tiny_pipeline import AIRPLANES


def _run(folder: Path, metrics: dict, details: dict | None = None, steps: int | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").write_text(json.dumps(metrics))
    if details is not None:
        (folder / "evaluate").mkdir(exist_ok=True)
        (folder / "evaluate" / "details.json").write_text(json.dumps(details))
    if steps is not None:
        (folder / "autoencoder").mkdir(exist_ok=True)
        (folder / "autoencoder" / "stage_times.json").write_text(json.dumps({"steps": steps}))
    return folder


def test_measure_table_cells_and_the_by_construction_label(tmp_path):
    run = load_run(
        _run(
            tmp_path / "a",
            {
                "toward_shape_kept_mean": 0.9,
                "toward_shape_kept_se": 0.01,
                "surface_follows_median": 0.97,
                "surface_follows_by_construction": True,
                "environment": {"cpu": "X", "cpu_kind": "AVX2", "cores": 2, "commit": "abc"},
            },
            steps=1200,
        ),
        "a",
    )
    table = measure_table([run])
    rows = {line.split(" | ")[0].lstrip("| "): line for line in table.splitlines()[2:]}
    assert "0.90 ± 0.01" in rows[MEASURES[3].label] and "| >= 0.8 |" in rows[MEASURES[3].label]
    assert "0.97 (by construction)" in rows["surface follows a handle moved 0.15"]
    assert "| 1200 |" in rows["autoencoder steps"]
    assert rows["chair leg IoU"].split(" | ")[1] == "-"  # no legs in the collection
    assert rows[MEASURES[1].label].split(" | ")[1] == "n/a / n/a"  # no reconstruction measured
    with pytest.raises(FileNotFoundError, match="has not finished its evaluate stage"):
        load_run(tmp_path / "missing")


def test_paired_effects_by_hand(tmp_path):
    rows = lambda values: [{"shape": s, "toward_shape_kept": v} for s, v in zip("abc", values)]  # noqa: E731
    a = _run(
        tmp_path / "a", {}, {"editability_rows": rows([0.9, 0.8, 0.7]), "per_shape": [{"shape": "a", "recon": 1.0}]}
    )
    b = _run(tmp_path / "b", {}, {"editability_rows": rows([0.8, 0.8, 0.6])})
    effects = paired_effects(a, b)
    mean, se, n = effects["toward a shape kept"]
    # differences 0.1, 0.0, 0.1: mean 1/15, sample sd sqrt(1/300), s.e. sd / sqrt(3)
    assert n == 3 and mean == pytest.approx(0.2 / 3) and se == pytest.approx((1 / 300) ** 0.5 / 3**0.5)
    assert "Chamfer x100" not in effects  # the reference run has no per-shape reconstruction
    # Plain lists of seeded draws pair by position.
    c = _run(tmp_path / "c", {}, {"noise_left_values": [0.5, 0.4, 0.3, float("nan")]})
    d = _run(tmp_path / "d", {}, {"noise_left_values": [0.3, 0.3, 0.3, 0.2]})
    mean, se, n = paired_effects(c, d)["SDF noise left"]
    assert n == 3 and mean == pytest.approx(0.1) and se == pytest.approx(0.1 / 3**0.5)


def test_readme_block_is_replaced_between_its_markers(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{README_BEGIN}\nold\n{README_END}\noutro\n")
    write_readme_block(readme, "new table")
    assert readme.read_text() == f"intro\n{README_BEGIN}\nnew table\n{README_END}\noutro\n"
    readme.write_text("no markers")
    with pytest.raises(ValueError, match="no <!-- results-table:begin -->"):
        write_readme_block(readme, "x")
    readme.write_text(f"{README_BEGIN}\n{README_END}\n")
    _run(tmp_path / "runs" / "one", {"recon_chamfer_x100": 3.5, "retrieval_chamfer_x100": 4.1})
    block = update_results(readme, runs=[(str(tmp_path / "runs" / "one"), "one"), (str(tmp_path / "absent"), "x")])
    assert "3.50 / 4.10" in block and "| one |" in block.splitlines()[0] + " |" and "machine not recorded" in block
    with pytest.raises(FileNotFoundError, match="none of the runs"):
        update_results(readme, runs=[(str(tmp_path / "absent"), "x")])


def test_a_run_not_present_keeps_its_column_and_provenance(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{README_BEGIN}\n{README_END}\noutro\n")
    env = {"cpu": "CPU A", "cpu_kind": "AVX2", "cores": 2, "commit": "abc", "date": "2026-01-01"}
    one, two = tmp_path / "runs" / "one", tmp_path / "runs" / "two"
    _run(one, {"recon_chamfer_x100": 3.5, "retrieval_chamfer_x100": 4.1, "environment": env})
    _run(two, {"recon_chamfer_x100": 9.0, "retrieval_chamfer_x100": 4.1})
    runs = [(str(one), "one"), (str(two), "two"), (str(tmp_path / "never"), "never")]
    update_results(readme, runs=runs)
    (one / "metrics.json").unlink()
    _run(two, {"recon_chamfer_x100": 8.0, "retrieval_chamfer_x100": 4.1})
    block = update_results(readme, runs=runs)
    header, chamfer = (
        block.splitlines()[0],
        next(r for r in block.splitlines() if r.startswith(f"| {MEASURES[1].label}")),
    )
    assert header == "| measure | one | two | paper / target |"  # order kept; a column never written stays out
    assert chamfer.split(" | ")[1:3] == ["3.50 / 4.10", "8.00 / 4.10"]  # one's kept, two's regenerated
    kept = next(r for r in block.splitlines() if r.startswith("- one: "))
    assert "CPU A (AVX2, 2 cores), commit abc, 2026-01-01" in kept and kept.endswith("the run folder is not present)")
    assert update_results(readme, runs=runs) == block  # kept again, marked once
    assert readme.read_text().startswith("intro\n") and readme.read_text().endswith("outro\n")


def test_ladder_rows_go_from_the_faithful_preset_to_the_cpu_preset(tmp_path):
    rows = ladder_rows("airplanes")
    assert rows == ladder("cpu") and rows[0] == "presets/paper-small"
    assert ladder_rows("chairs")[-1] == "variants/collections/chairs-cpu"
    configs = ladder_configs(AIRPLANES, [f"runs_dir={tmp_path}", "logger.mode=disabled"])
    assert [i for i, _, _ in configs] == list(range(len(rows)))
    first, last = configs[0][2], configs[-1][2]
    assert first.preset == "paper-small" and first.network.decoder.inputs.warp is None and first.shared_run is None
    assert Path(last.shared_run).name == row_slug(len(rows) - 2, rows[-2])
    # The last row is the cpu preset, but for the ladder's fixed steps: every method value the same.
    from experiments.config import load_config

    cpu = load_config(AIRPLANES, [f"runs_dir={tmp_path}", "logger.mode=disabled", "+studies/ladder"])
    assert last.network == cpu.network and last.losses == cpu.losses and last.handles == cpu.handles
    assert last.handle_encoder.augment == cpu.handle_encoder.augment
    # Every row trains the same steps, and a row shares the stages its switch leaves alone with the row before.
    assert {c.autoencoder.max_steps for _, _, c in configs} == {1200}
    keys = [stage_keys(c) for _, _, c in configs]
    assert len({k["canonicalizer"] for k in keys}) == 1
    decoder_rows = [i for i, r in enumerate(rows) if r.startswith("variants/decoder/")]
    assert all(keys[i]["handle_encoder"] == keys[i - 1]["handle_encoder"] for i in decoder_rows)
    assert all(keys[i]["autoencoder"] != keys[i - 1]["autoencoder"] for i in range(1, len(rows)))
    seeds = ladder_configs(AIRPLANES, [f"runs_dir={tmp_path}"], seeds=[0, 1], rows=[0])
    assert [(i, s) for i, s, _ in seeds] == [(0, 0), (0, 1)] and seeds[1][2].runs_dir.endswith("-ladder-seed1")
    assert "no row has finished yet" in ladder_table(AIRPLANES, [f"runs_dir={tmp_path}"])


def test_the_ladder_keeps_the_rows_not_trained_here_from_its_earlier_file(tmp_path):
    overrides = [f"runs_dir={tmp_path}", "logger.mode=disabled"]
    configs = ladder_configs(AIRPLANES, overrides, rows=[0, 1, 2])
    folder = {i: Path(str(c.runs_dir)) / str(c.name) for i, _, c in configs}
    rows = lambda values: [{"shape": s, "toward_shape_kept": v} for s, v in zip("abc", values)]  # noqa: E731
    env = {"cpu": "CPU B", "cpu_kind": "AVX2", "cores": 2, "commit": "new", "date": "2026-02-02"}
    for i, values in ((0, [0.5, 0.5, 0.5]), (1, [0.6, 0.7, 0.8]), (2, [0.7, 0.7, 0.9])):
        _run(folder[i], {"toward_shape_kept_mean": values[0], "environment": env}, {"editability_rows": rows(values)})
    first = ladder_table(AIRPLANES, overrides)
    assert "| 1 | n/a | **+0.200 ± 0.058** |" in first and first.count("CPU B") == 3
    # Rows 0 and 1 are gone (another machine); row 1 is trained again with other figures, row 2 is not.
    for i in (0, 2):
        (folder[i] / "metrics.json").unlink()
    env["cpu"] = "CPU C"
    _run(folder[1], {"toward_shape_kept_mean": 0.9, "environment": env}, {"editability_rows": rows([0.9, 0.9, 0.9])})
    again = ladder_table(AIRPLANES, overrides, earlier=first)
    toward = next(r for r in again.splitlines() if r.startswith(f"| {MEASURES[3].label}"))
    assert toward.split(" | ")[1:4] == ["0.50", "0.90", "0.70"]  # 0 and 2 kept, 1 from its new run
    where = [r for r in again.split("Where each column was computed:")[1].splitlines() if r.startswith("- ")]
    assert ["CPU C" in r for r in where] == [False, True, False] and where[0].endswith("folder is not present)")
    effects = {r[:5]: r for r in again.splitlines() if r.startswith(("| 1 |", "| 2 |"))}
    # Row 2 keeps its effect with its column; row 1's earlier effect paired its earlier weights, and the row
    # before it is not here to pair the new ones with.
    assert effects["| 2 |"] in first.splitlines()
    assert set(effects["| 1 |"].strip("| ").split(" | ")[1:]) == {"n/a"} and "n/a in run 1: trained here" in again
    # Without an earlier file a row whose row before is gone still gets its (n/a) effect row.
    (folder[1] / "metrics.json").unlink()
    _run(folder[2], {"toward_shape_kept_mean": 0.7, "environment": env}, {"editability_rows": rows([0.7, 0.7, 0.9])})
    alone = ladder_table(AIRPLANES, overrides)
    row_2 = next(r for r in alone.splitlines() if r.startswith("| 2 |"))
    assert set(row_2.strip("| ").split(" | ")[1:]) == {"n/a"} and "n/a in run 2: trained here" in alone
