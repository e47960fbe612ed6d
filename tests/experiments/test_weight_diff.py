"""`experiments.weight_diff`: two runs' checkpoints compared tensor by tensor."""

from __future__ import annotations

import shutil

import pytest
import torch

from experiments.cli import main
from experiments.weight_diff import compare_runs, compare_stage


def test_a_run_against_itself_is_identical(tiny_run):
    (diff,) = compare_runs(tiny_run, tiny_run, stages=["autoencoder"])
    assert diff.stage == "autoencoder" and diff.identical and diff.shared > 0


def test_a_perturbed_tensor_is_found_with_its_size(tiny_run, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(tiny_run / "autoencoder", copy / "autoencoder")
    path = copy / "autoencoder" / "autoencoder.ckpt"
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    name = next(k for k, v in checkpoint["state_dict"].items() if v.is_floating_point() and v.numel() > 1)
    checkpoint["state_dict"][name] = checkpoint["state_dict"][name].clone()
    checkpoint["state_dict"][name].view(-1)[1] += 0.25
    checkpoint["state_dict"]["extra.weight"] = torch.zeros(2)
    torch.save(checkpoint, path)

    diff = compare_stage(tiny_run, copy, "autoencoder")
    assert diff.max_abs_diff == pytest.approx(0.25, rel=1e-3)
    assert diff.only_b == ("extra.weight",) and not diff.only_a and not diff.identical

    assert main(["compare-weights", str(tiny_run), str(copy), "--stages", "autoencoder"]) == 1
    assert "DIFFERENT" in capsys.readouterr().out


def test_a_missing_checkpoint_names_the_file(tiny_run):
    # the tiny run holds the autoencoder stage only
    with pytest.raises(FileNotFoundError, match="canonicalizer.ckpt"):
        compare_runs(tiny_run, tiny_run)


def test_a_renamed_decoder_tensor_compares_under_its_new_name(tiny_run, tmp_path):
    runs = []
    for side, name in (("old", "decoder.log_warp_sigma"), ("new", "decoder.inputs.warp.log_sigma")):
        folder = tmp_path / side / "autoencoder"
        folder.mkdir(parents=True)
        checkpoint = torch.load(tiny_run / "autoencoder" / "autoencoder.ckpt", map_location="cpu", weights_only=False)
        checkpoint["state_dict"][name] = torch.tensor(-1.2)
        torch.save(checkpoint, folder / "autoencoder.ckpt")
        runs.append(tmp_path / side)
    assert compare_stage(*runs, "autoencoder").identical
