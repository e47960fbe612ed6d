"""The comparison report: Markdown table with the paper's numbers, PNG curves and renders, wandb table."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments.report import build_report
from experiments.report_figures import read_csv_log
from experiments.report_table import PAPER, RunInfo, metrics_table


def _info(name: str, family: str, **metrics) -> RunInfo:
    return RunInfo(path=Path(name), name=name, family=family, preset="cpu", ablation="full", config={}, metrics=metrics)


def test_table_puts_paper_numbers_beside_ours():
    runs = [_info("a", "chairs", noise_left_mean=0.5, cov_percent=40.0), _info("b", "chairs", noise_left_mean=0.25)]
    header, rows = metrics_table(runs)
    assert header[1].startswith("a (procedural chairs") and header[-1] == "paper (ShapeNet chair)"
    by_label = {r[0]: r for r in rows}
    noise = by_label["SDF noise left after one re-projection, mean"]
    assert noise[1:] == ["50.0%", "25.0%", "59.5% (chair)"]
    assert by_label["COV % (variations)"][1:] == ["40.0", "n/a", "52.3 (chair)"]
    assert PAPER["segmentation_accuracy"]["airplane"] == 0.675


def test_read_csv_log(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("epoch,step,train/loss,val/loss\n0,9,0.5,\n0,9,,0.7\n1,19,0.25,\n")
    series = read_csv_log(path)
    assert series["train/loss"] == [(9.0, 0.5), (19.0, 0.25)] and series["val/loss"] == [(9.0, 0.7)]


def test_report_writes_markdown_pngs_and_wandb(tiny_pipeline, tmp_path):
    run = tiny_pipeline.run
    out = tmp_path / "report.md"
    result = build_report([run], out, wandb_mode="offline")
    text = out.read_text()
    assert "| metric |" in text and "paper (ShapeNet airplane)" in text and "procedural airplanes" in text
    pngs = [Path(p) for p in result["pngs"]]
    names = {p.name for p in pngs}
    assert {"loss_canonicalizer.png", "loss_handle_encoder.png", "loss_autoencoder.png", "metrics.png"} <= names
    assert any(n.startswith("recon_") for n in names) and any(n.startswith("transfer_") for n in names)
    for p in pngs:
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({p.relative_to(tmp_path).as_posix()})" in text
    offline = list((Path(result["files"]) / "wandb").glob("offline-run-*"))
    assert offline and any(any(r.glob("*.wandb")) for r in offline)


def test_report_names_an_unfinished_run(tmp_path):
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "config.yaml").write_text("name: half\n")
    with pytest.raises(FileNotFoundError, match="metrics.json"):
        build_report([tmp_path / "half"], tmp_path / "r.md", wandb_mode="disabled")
