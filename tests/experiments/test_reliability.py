"""Reliability end to end: SIGKILL + resume (deterministic), NaN losses, bad configs, damaged and shared caches.

The resume test runs the tiny preset twice from shared early stages: once straight, once killed with
SIGKILL after the autoencoder's first checkpoint and restarted with the same command; in
deterministic mode both must end with the same weights and validation loss.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from callbacks.epoch_seed import EpochSeed
from callbacks.nan_guard import NonFiniteLossError
from datamodules.cache import UNIFORM_NAME, open_collection
from datamodules.config import DataConfig
from datamodules.prepare import collection_root_for, prepare_collection
from datamodules.sources import SAMPLE_KEYS
from experiments import trainers
from experiments.cli import main as cli_main
from experiments.config import load_config
from experiments.run_context import RunContext
from experiments.runner import run_experiment, stage_keys

ROOT = Path(__file__).resolve().parents[2]
AIRPLANES = ROOT / "experiments" / "airplanes.yaml"
# Relative tolerance on the final validation losses of the straight and the resumed run; measured
# difference: 0 (bitwise equal weights) with EpochSeed, ~1e-3 without it.
RESUME_RTOL = 1e-4

# The resume test runs stages.py and trainers.py as they are: a repeatable resume needs EpochSeed among
# make_trainer's callbacks and each training stage seeded before it builds its module (seed_stage). Without either
# it fails.


def _tiny(tmp: Path, name: str, **extra) -> list[str]:
    items = {
        "preset": "tiny", "name": name, "runs_dir": str(tmp / "runs"), "data.cache_dir": str(tmp / "cache"),
        "logger.mode": "disabled", "trainer.deterministic": "true",
        # Keep the autoencoder's epochs short: the callbacks still run at the end of the fit.
        "callbacks.mesh_every_n_epochs": 1000, "callbacks.projection_every_n_epochs": 1000,
        "callbacks.segmentation_every_n_epochs": 1000, "callbacks.n_mesh_shapes": 0,
        "callbacks.n_projection_shapes": 0, "callbacks.n_segmentation_shapes": 0,
        "canonicalizer.max_epochs": 1, "handle_encoder.max_epochs": 1, "data.n_shapes": 8, **extra,
    }  # fmt: skip
    return [f"{k}={v}" for k, v in items.items()]


TRAIN_STAGES = ["prepare", "canonicalizer", "handles", "handle_encoder", "autoencoder"]


def _state_dict(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


def test_make_trainer_seeds_every_epoch(tmp_path):
    """The trainer factory itself adds EpochSeed (the resume test below fails without it)."""
    cfg = load_config(AIRPLANES, _tiny(tmp_path, "seeded"))
    ctx = RunContext(cfg=cfg, run_dir=tmp_path / "runs" / "seeded", keys=stage_keys(cfg))
    for stage in ("canonicalizer", "handle_encoder", "autoencoder"):
        trainer = trainers.make_trainer(ctx, stage, [])
        assert [cb.seed for cb in trainer.callbacks if isinstance(cb, EpochSeed)] == [cfg.seed], stage


@pytest.mark.slow
def test_sigkill_resume_matches_uninterrupted_run(tmp_path):
    epochs = 3
    base = _tiny(tmp_path, "base")
    run_experiment(load_config(AIRPLANES, base), stages=TRAIN_STAGES[:-1])
    shared = {"shared_run": str(tmp_path / "runs" / "base"), "autoencoder.max_epochs": epochs}

    straight_cfg = load_config(AIRPLANES, _tiny(tmp_path, "straight", **shared))
    straight = {r.name: r for r in run_experiment(straight_cfg, stages=TRAIN_STAGES)}["autoencoder"]
    assert not straight.skipped and straight.metrics["resumed_from_step"] == 0

    overrides = _tiny(tmp_path, "killed", **shared)
    cmd = [sys.executable, "-m", "experiments.cli", "train", str(AIRPLANES), *overrides,
           "--stages", ",".join(TRAIN_STAGES)]  # fmt: skip
    env = {**os.environ, "WANDB_MODE": "disabled"}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stage_dir = tmp_path / "runs" / "killed" / "autoencoder"
    last = stage_dir / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + 600  # a guard against a hung process, not a speed check
    while not last.is_file() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate()
    assert last.is_file(), f"no autoencoder checkpoint before the kill: {err.decode()[-2000:]}"
    assert proc.returncode == -signal.SIGKILL, "the stage finished before it could be killed"
    assert json.loads((stage_dir / "stage.json").read_text())["status"] == "running"

    resumed = {r.name: r for r in run_experiment(load_config(AIRPLANES, overrides), stages=TRAIN_STAGES)}
    assert all(resumed[s].skipped for s in TRAIN_STAGES[:-1])
    auto = resumed["autoencoder"]
    assert not auto.skipped and 0 < auto.metrics["resumed_from_step"] < auto.metrics["steps"]
    assert auto.metrics["epochs"] == straight.metrics["epochs"] == epochs
    assert auto.metrics["steps"] == straight.metrics["steps"]
    for key in ("val/loss", "val/loss_rec"):
        assert auto.metrics[key] == pytest.approx(straight.metrics[key], rel=RESUME_RTOL), key
    a = _state_dict(tmp_path / "runs" / "straight" / "autoencoder" / "autoencoder.ckpt")
    b = _state_dict(stage_dir / "autoencoder.ckpt")
    assert a.keys() == b.keys()
    worst = max(float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point())
    scale = max(float(a[k].double().abs().max()) for k in a if a[k].is_floating_point())
    assert worst <= RESUME_RTOL * scale, f"weights differ by {worst:.3g} (largest weight {scale:.3g})"


# ------------------------------------------------------------------------------------------ EpochSeed
def test_epoch_seed_is_what_makes_a_resume_repeat_the_straight_run(tmp_path):
    """Plain Trainer: shuffled batches with global-RNG noise; 4 epochs straight vs 2 + resume to 4."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint
    from torch.utils.data import DataLoader, Dataset

    class Noisy(Dataset):
        def __len__(self) -> int:
            return 12

        def __getitem__(self, i: int) -> torch.Tensor:
            return torch.randn(3) + i

    class Fit(L.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.lin = torch.nn.Linear(3, 1)

        def training_step(self, batch, batch_idx):
            return (self.lin(batch + torch.rand(1)) ** 2).mean()

        def validation_step(self, batch, batch_idx):
            torch.rand(7)  # validation consuming randomness must not matter either

        def configure_optimizers(self):
            return torch.optim.Adam(self.parameters(), lr=1e-2)

        def train_dataloader(self):
            return DataLoader(Noisy(), batch_size=4, shuffle=True)

        def val_dataloader(self):
            return DataLoader(Noisy(), batch_size=4)

    def fit(folder: Path, epochs: int, seeded: bool, resume: bool = False) -> torch.Tensor:
        L.seed_everything(0, verbose=False)
        callbacks = [ModelCheckpoint(dirpath=folder, save_last=True, every_n_epochs=1)]
        trainer = L.Trainer(max_epochs=epochs, callbacks=callbacks + ([EpochSeed(0)] if seeded else []),
                            logger=False, enable_progress_bar=False, enable_model_summary=False,
                            deterministic=True, num_sanity_val_steps=0, default_root_dir=folder)  # fmt: skip
        module = Fit()
        trainer.fit(module, ckpt_path=str(folder / "last.ckpt") if resume else None)
        return module.lin.weight.detach().clone()

    for seeded in (True, False):
        tag = "seeded" if seeded else "plain"
        straight = fit(tmp_path / f"{tag}-straight", 4, seeded)
        fit(tmp_path / f"{tag}-resumed", 2, seeded)
        resumed = fit(tmp_path / f"{tag}-resumed", 4, seeded, resume=True)
        if seeded:
            assert torch.equal(straight, resumed)
        else:  # what EpochSeed fixes: Lightning does not restore the global RNG state
            assert not torch.allclose(straight, resumed, rtol=1e-4, atol=0)


# ------------------------------------------------------------------------------------------- numerics
def test_nan_loss_stops_stage_and_keeps_last_good_checkpoint(tmp_path):
    """make_trainer's callbacks on the real autoencoder: NaN in `uniform` at step 3 stops the fit there."""
    import lightning as L
    from torch.utils.data import DataLoader

    from experiments.config import section
    from lightning_modules.style_autoencoder_module import StyleAutoencoderModule

    bad_step, batch_size, n_items = 3, 2, 4  # 2 steps per epoch: a checkpoint after step 2 (epoch 0)

    class NanAtStep(StyleAutoencoderModule):
        def training_step(self, batch, batch_idx):
            if self.global_step == bad_step:
                batch = {**batch, "uniform": batch["uniform"].clone()}
                batch["uniform"][0, :, 3] = float("nan")
            return super().training_step(batch, batch_idx)

    def items(seed: int) -> list[dict[str, torch.Tensor]]:
        """Spheres of different radii at positions shared by every item (what the datamodule serves)."""
        g = torch.Generator().manual_seed(seed)
        xyz = torch.rand(64, 3, generator=g) * 2.2 - 1.1
        out = []
        for i in range(n_items):
            near = torch.rand(32, 3, generator=g) * 2 - 1
            radius = 0.3 + 0.1 * i

            def sdf(p: torch.Tensor, radius: float = radius) -> torch.Tensor:
                return p.norm(dim=-1, keepdim=True) - radius

            out.append({"uniform": torch.cat([xyz, sdf(xyz)], -1), "near": torch.cat([near, sdf(near)], -1)})
        return out

    class Data(L.LightningDataModule):
        def train_dataloader(self):
            return DataLoader(items(0), batch_size=batch_size, drop_last=True)

        def val_dataloader(self):
            return DataLoader(items(1), batch_size=batch_size)

    cfg = load_config(AIRPLANES, _tiny(tmp_path, "nan", **{"autoencoder.max_epochs": 5}))
    ctx = RunContext(cfg=cfg, run_dir=tmp_path / "runs" / "nan", keys=stage_keys(cfg))
    module = NanAtStep(network=section(cfg, "network"), losses=section(cfg, "losses"),
                       optim=section(cfg, "autoencoder.optim"), handle_encoder_checkpoint=None)  # fmt: skip
    trainer = trainers.make_trainer(ctx, "autoencoder", trainers.make_loggers(ctx, "autoencoder"))
    with pytest.raises(NonFiniteLossError) as info:
        trainer.fit(module, datamodule=Data())
    message = str(info.value)
    assert "stage 'autoencoder'" in message and f"step {bad_step}" in message
    assert "train/loss_rec" in info.value.terms and "train/loss_rec" in message
    assert all(bool(torch.isfinite(p).all()) for p in module.parameters())  # the bad step never happened
    last = ctx.stage_dir("autoencoder") / "checkpoints" / "last.ckpt"
    assert str(last) in message
    state = torch.load(last, map_location="cpu", weights_only=False)
    assert state["global_step"] == 2 and state["epoch"] == 0  # the pre-NaN checkpoint
    restored = StyleAutoencoderModule.load_from_checkpoint(last, map_location="cpu")
    assert all(bool(torch.isfinite(p).all()) for p in restored.parameters())
    code = restored.encode(items(2)[0]["uniform"][None])
    assert all(bool(torch.isfinite(v).all()) for v in code.values())


# -------------------------------------------------------------------------------------------- configs
def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """`shape-edit ARGV` in-process, as the console script would end: (exit status, stdout, stderr)."""
    try:
        rc = cli_main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code if isinstance(exc.code, int) else 1
    except Exception as exc:  # an uncaught error: Python prints it and exits with 1
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        rc = 1
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture
def experiment_yaml(tmp_path) -> Path:
    path = tmp_path / "experiment.yaml"
    path.write_text(
        "name: reliability\npreset: tiny\nlogger:\n  mode: disabled\n"
        f"runs_dir: {tmp_path / 'runs'}\ndata:\n  source: procedural\n  family: chairs\n"
        f"  cache_dir: {tmp_path / 'cache'}\n"
    )
    return path


@pytest.mark.parametrize("command", ["prepare", "train"])
@pytest.mark.parametrize(
    "override, expected",
    [
        ("data.n_uniforms=64", ["unknown config key", "data.n_uniforms", "data.n_uniform"]),
        ("autoencoder.max_epoch=3", ["unknown config key", "autoencoder.max_epoch", "autoencoder.max_epochs"]),
        ("data.n_near=lots", ["data.n_near", "expected int"]),
        ("trainer.deterministic=maybe", ["trainer.deterministic", "expected bool"]),
        ("data.source=web", ["data.source", "procedural", "mesh_folder"]),
    ],
)
def test_bad_config_fails_at_start_with_key_and_hint(experiment_yaml, tmp_path, capsys, command, override, expected):
    rc, _, err = _cli([command, experiment_yaml, override], capsys)
    assert rc == 2, err
    for text in expected:
        assert text in err, (text, err)
    assert len(err.strip().splitlines()) == 1  # one line, no traceback
    assert not (tmp_path / "cache").exists() and not (tmp_path / "runs").exists()  # nothing ran


def test_bad_config_in_the_yaml_file_names_the_file(tmp_path, capsys):
    path = tmp_path / "typo.yaml"
    path.write_text("name: typo\npreset: tiny\nautoencoder:\n  batchsize: 4\n")
    rc, _, err = _cli(["prepare", path], capsys)
    assert rc == 2 and str(path) in err and "autoencoder.batchsize" in err and "autoencoder.batch_size" in err


@pytest.mark.parametrize("command", ["prepare", "train"])
@pytest.mark.parametrize("case", ["missing_folder", "empty_folder", "only_unsupported", "zero_shapes"])
def test_missing_or_empty_collection_fails_at_start(experiment_yaml, tmp_path, capsys, command, case):
    empty = tmp_path / "empty"
    empty.mkdir()
    if case == "only_unsupported":
        (empty / "model.fbx").write_bytes(b"Kaydara FBX Binary")
        (empty / "notes.txt").write_text("no meshes")
    overrides = {
        "missing_folder": ["data.source=mesh_folder", f"data.root={tmp_path / 'nonexistent'}"],
        "empty_folder": ["data.source=mesh_folder", f"data.root={empty}"],
        "only_unsupported": ["data.source=mesh_folder", f"data.root={empty}"],
        "zero_shapes": ["data.n_shapes=0"],
    }[case]
    expected = {
        "missing_folder": "does not exist",
        "empty_folder": "holds no mesh files",
        "only_unsupported": "holds no mesh files",
        "zero_shapes": "data.n_shapes must be >= 1",
    }[case]
    rc, _, err = _cli([command, experiment_yaml, *overrides], capsys)
    assert rc == 2 and expected in err, err
    assert not (tmp_path / "cache").exists()  # failed before preparing anything
    assert not (tmp_path / "runs" / "reliability" / "canonicalizer").exists()  # ... and before training


# --------------------------------------------------------------------------------------------- caches
def _cache_cfg(folder: Path, cache: Path, workers: int = 0) -> DataConfig:
    return DataConfig(source="mesh_folder", root=str(folder), cache_dir=str(cache), n_uniform=512, n_near=512,
                      n_surface=128, workers=workers)  # fmt: skip


@pytest.fixture
def prepared(make_mesh_folder, tmp_path):
    cfg = _cache_cfg(make_mesh_folder(3), tmp_path / "cache")
    collection = prepare_collection(cfg, progress=False)
    return cfg, collection


@pytest.mark.parametrize("where", [0.1, 0.5, 0.9])
def test_flipped_byte_is_detected_and_rebuilt(prepared, where):
    cfg, collection = prepared
    victim = collection.shape_ids[0]
    path = collection.shape_path(victim)
    good = path.read_bytes()
    damaged = bytearray(good)
    damaged[int(where * len(good))] ^= 0x01  # one bit: zip CRCs may or may not catch it, the sha256 does
    path.write_bytes(bytes(damaged))
    opened = open_collection(collection.root)
    assert opened.find_corrupt() == [victim]
    with pytest.raises(ValueError, match="checksum mismatch"):
        opened.load(victim)
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == 1 and path.read_bytes() == good
    assert open_collection(collection.root).find_corrupt() == []


def test_truncated_npz_is_detected_and_rebuilt(prepared):
    cfg, collection = prepared
    path = collection.shape_path(collection.shape_ids[2])
    good = path.read_bytes()
    for size in (0, 10, len(good) - 1):
        path.write_bytes(good[:size])
        with pytest.raises(ValueError, match="checksum mismatch"):
            open_collection(collection.root).load(collection.shape_ids[2])
        assert prepare_collection(cfg, progress=False).n_prepared_now == 1
        assert path.read_bytes() == good


@pytest.mark.parametrize("damage", ["truncated", "not_a_dict", "no_shapes", "wrong_sha", "missing_entry"])
def test_corrupt_manifest_is_detected_and_rebuilt(prepared, damage):
    cfg, collection = prepared
    manifest_path = collection.root / "manifest.json"
    text = manifest_path.read_text()
    manifest = json.loads(text)
    rebuilt_now = 3
    if damage == "truncated":
        manifest_path.write_text(text[: len(text) // 2])
    elif damage == "not_a_dict":
        manifest_path.write_text("[1, 2, 3]")
    elif damage == "no_shapes":
        manifest_path.write_text(json.dumps({**manifest, "shapes": None}))
    elif damage == "wrong_sha":
        manifest["shapes"][collection.shape_ids[1]]["sha256"] = "0" * 64
        manifest_path.write_text(json.dumps(manifest))
        rebuilt_now = 1
    else:
        del manifest["shapes"][collection.shape_ids[1]]
        manifest_path.write_text(json.dumps(manifest))
        rebuilt_now = 1
    if damage in ("wrong_sha",):
        with pytest.raises(ValueError, match="checksum mismatch"):
            open_collection(collection.root).load(collection.shape_ids[1])
    else:
        with pytest.raises(ValueError, match="manifest|shape_ids without entries"):
            open_collection(collection.root)
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == rebuilt_now and again.shape_ids == collection.shape_ids
    fresh = open_collection(collection.root)
    assert fresh.find_corrupt() == [] and fresh.manifest["shapes"] == collection.manifest["shapes"]


@pytest.mark.parametrize("damage", ["missing", "flipped", "truncated"])
def test_damaged_uniform_positions_are_detected_and_rebuilt(prepared, damage):
    from datamodules.shape_datamodule import ShapeDataModule

    cfg, collection = prepared
    path = collection.root / UNIFORM_NAME
    good = path.read_bytes()
    if damage == "missing":
        path.unlink()
    elif damage == "flipped":
        data = bytearray(good)
        data[-5] ^= 0x10  # inside the float data: still a valid .npy with one wrong position
        path.write_bytes(bytes(data))
    else:
        path.write_bytes(good[: len(good) // 2])
    opened = open_collection(collection.root)
    assert opened.find_corrupt() == [UNIFORM_NAME]
    error = FileNotFoundError if damage == "missing" else ValueError
    with pytest.raises(error, match="re-run prepare"):
        _ = opened.uniform_positions
    with pytest.raises(error, match="re-run prepare"):
        ShapeDataModule(str(collection.root), batch_size=2, uniform_per_item=64, near_per_item=64,
                        surface_per_item=32, val_fraction=0.0, test_fraction=0.0).setup()  # fmt: skip
    again = prepare_collection(cfg, progress=False)
    assert again.n_prepared_now == 0 and path.read_bytes() == good  # the shapes stayed valid
    np.testing.assert_array_equal(open_collection(collection.root).uniform_positions, np.load(path))


@pytest.mark.slow
def test_two_concurrent_prepare_commands_share_one_cache(make_mesh_folder, tmp_path):
    """Two `shape-edit prepare` processes (2 workers each) on the same cache at the same time.

    Slow: six processes on the machine's cores (two commands, two workers each); the default suite covers the
    cache lock and two forked prepares on one cache (tests/datamodules/test_cache.py)."""
    folder = make_mesh_folder(8)
    (folder / "broken.obj").write_bytes(b"v 0 0 0\nf 1 2 3\n")
    config = tmp_path / "prepare.yaml"
    config.write_text(
        f"name: shared\npreset: tiny\ndata:\n  source: mesh_folder\n  root: {folder}\n"
        f"  cache_dir: {tmp_path / 'cache'}\n  n_uniform: 1024\n  n_near: 1024\n  n_surface: 256\n  workers: 2\n"
    )
    cmd = [sys.executable, "-m", "experiments.cli", "prepare", str(config)]
    env = {**os.environ, "WANDB_MODE": "disabled"}
    procs = [subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    outputs = [p.communicate(timeout=180) for p in procs]
    for proc, (out, err) in zip(procs, outputs):
        assert proc.returncode == 0, err.decode()[-2000:]
        assert b"broken.obj" in out  # each run reports the bad file
    cfg = _cache_cfg(folder, tmp_path / "cache")
    cfg.n_uniform, cfg.n_near, cfg.n_surface = 1024, 1024, 256
    collection = open_collection(collection_root_for(cfg))
    assert len(collection.shape_ids) == 8 and collection.find_corrupt() == []
    for shape_id in collection.shape_ids:
        arrays = collection.load(shape_id)
        assert set(arrays) == set(SAMPLE_KEYS) and all(np.all(np.isfinite(a)) for a in arrays.values())
    assert [Path(f).name for f, _ in collection.failures] == ["broken.obj"]
    assert not list(collection.root.rglob("*.tmp"))
    assert prepare_collection(cfg, progress=False).n_prepared_now == 0


# ------------------------------------------------------------------------------------------ CSV history
def _csv(path: Path, fields: list[str], rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def _steps(path: Path) -> list[int]:
    with open(path, newline="") as fh:
        return [int(r["step"]) for r in csv.DictReader(fh)]


def test_a_resumed_stage_keeps_its_csv_history_across_two_interruptions(tmp_path):
    """Lightning's CSVLogger deletes metrics.csv when a resumed fit starts; the rows before the checkpoint's
    step survive two interruptions and come back in front of the resumed fit's, replayed steps dropped."""
    from experiments.csv_history import CSV_HISTORY, restore_csv_history, stash_csv_history

    _csv(
        tmp_path / "metrics.csv",
        ["epoch", "step", "train/loss"],
        [{"epoch": 0, "step": s, "train/loss": s} for s in range(10)],
    )
    stash_csv_history(tmp_path, resumed_from_step=6)  # the first attempt got to step 9, its checkpoint is at 6
    assert _steps(tmp_path / CSV_HISTORY) == [0, 1, 2, 3, 4, 5]
    _csv(
        tmp_path / "metrics.csv",
        ["epoch", "step", "train/loss"],
        [{"epoch": 1, "step": s, "train/loss": s} for s in range(6, 10)],
    )
    stash_csv_history(tmp_path, resumed_from_step=8)  # the second attempt got to step 9 again, checkpoint at 8
    assert _steps(tmp_path / CSV_HISTORY) == list(range(8))
    _csv(
        tmp_path / "metrics.csv",
        ["epoch", "step", "train/loss", "val/loss"],
        [{"epoch": 2, "step": s, "train/loss": s, "val/loss": 2 * s} for s in range(8, 12)],
    )
    restore_csv_history(tmp_path)
    assert _steps(tmp_path / "metrics.csv") == list(range(12)) and not (tmp_path / CSV_HISTORY).exists()
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["val/loss"] == "" and rows[-1]["val/loss"] == "22"
    restore_csv_history(tmp_path)  # a straight fit (nothing stashed) leaves its log alone
    assert _steps(tmp_path / "metrics.csv") == list(range(12))
