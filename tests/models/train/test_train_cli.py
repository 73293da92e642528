"""``occupancy train`` end to end on a tiny drawn dataset: outputs, resume, bad arguments."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from models.train import TrainConfig, train
from models.weights import load_weights
from service.cli import main

TINY = [
    "--variant",
    "sarm-tiny",
    "--input-size",
    "128",
    "--batch",
    "4",
    "--warmup-steps",
    "2",
    "--no-pretrained",
    "--no-progress",
    "--seed",
    "3",
]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def train_argv(dataset: Path, out: Path, *extra: str) -> list[str]:
    """``occupancy train`` for 2 epochs of the tiny recipe on ``dataset`` (also the validation set)."""
    return [
        "train",
        "--data",
        str(dataset),
        "--val",
        str(dataset),
        "--epochs",
        "2",
        "--out",
        str(out),
        *extra,
        *TINY,
    ]


def tiny_config(dataset: Path, out: Path, **overrides: object) -> TrainConfig:
    """The tiny recipe of ``TINY`` as a ``TrainConfig`` on ``dataset`` (also the validation set)."""
    fields: dict[str, object] = {
        "variant": "sarm-tiny",
        "input_size": 128,
        "batch": 4,
        "warmup_steps": 2,
        "pretrained": False,
        "seed": 3,
        **overrides,
    }
    return TrainConfig(data=[str(dataset)], val=str(dataset), out=str(out), **fields)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def tiny_run(drawn_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "full"
    code = main(train_argv(drawn_dataset, out))
    assert code == 0
    return out


def test_tiny_run_writes_checkpoint_csv_png_and_weights(tiny_run: Path) -> None:
    for name in ("last.pt", "best.pt", "weights.pt", "metrics.csv", "steps.csv", "curves.png"):
        assert (tiny_run / name).is_file(), name
    assert (tiny_run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    epochs = rows(tiny_run / "metrics.csv")
    assert [r["epoch"] for r in epochs] == ["1", "2"]
    assert all(0.0 <= float(r["val_ap50"]) <= 1.0 and float(r["loss"]) > 0 for r in epochs)
    _, meta = load_weights(tiny_run / "weights.pt", expect_variant="sarm-tiny")
    assert meta.input_size == 128
    assert 0.0 < meta.conf_threshold < 1.0
    assert meta.recipe["command"].startswith("occupancy train --data ")
    assert "--variant sarm-tiny" in meta.recipe["command"]
    assert meta.recipe["epochs_done"] == 2 and meta.recipe["train_seconds"] > 0
    assert "val_ap50" in meta.metrics


def test_iou_aware_run_with_several_anchors_records_its_loss_settings(
    drawn_dataset: Path, tmp_path: Path
) -> None:
    args = ["train", "--data", str(drawn_dataset), "--val", str(drawn_dataset), "--out", str(tmp_path)]
    assert main([*args, *TINY, "--epochs", "1", "--anchor-ratio", "4", "--conf-target", "iou"]) == 0
    _, meta = load_weights(tmp_path / "weights.pt")
    assert "--anchor-ratio 4.0 --conf-target iou" in meta.recipe["command"]
    config = torch.load(tmp_path / "last.pt", weights_only=False)["config"]
    assert config["anchor_ratio"] == 4.0 and config["conf_target"] == "iou"
    assert all(float(r["loss"]) > 0 for r in rows(tmp_path / "steps.csv"))


def test_resume_continues_exactly_like_an_uninterrupted_run(
    tiny_run: Path, drawn_dataset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "interrupted"
    cfg = tiny_config(drawn_dataset, out, epochs=2)
    train(cfg, progress=False, stop_after=1)
    assert [r["epoch"] for r in rows(out / "metrics.csv")] == ["1"]
    code = main(train_argv(drawn_dataset, out, "--resume", str(out / "last.pt")))
    assert code == 0
    resumed, full = rows(out / "metrics.csv"), rows(tiny_run / "metrics.csv")
    assert [r["epoch"] for r in resumed] == ["1", "2"]
    for key in ("step", "loss", "xy", "conf_neg", "val_ap50"):
        assert float(resumed[1][key]) == pytest.approx(float(full[1][key]), rel=1e-4, abs=1e-6), key
    a = torch.load(out / "last.pt", weights_only=False)["model"]
    b = torch.load(tiny_run / "last.pt", weights_only=False)["model"]
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=1e-4, atol=1e-5)


def test_a_budget_spent_before_training_starts_still_gives_weights(
    drawn_dataset: Path, tmp_path: Path
) -> None:
    """A budget the set-up alone used up (a loaded machine) ends after one truncated, validated epoch."""
    out = tmp_path / "short"
    cfg = tiny_config(drawn_dataset, out, epochs=5, max_minutes=1e-9)
    result = train(cfg, progress=False)
    epochs = rows(out / "metrics.csv")
    assert [(r["epoch"], r["truncated"]) for r in epochs] == [("1", "1")]
    assert int(epochs[0]["step"]) == 1  # one batch, then the budget stops it
    assert load_weights(result.weights)[1].variant == "sarm-tiny"


def test_validation_every_few_epochs_and_always_at_the_last(drawn_dataset: Path, tmp_path: Path) -> None:
    train(tiny_config(drawn_dataset, tmp_path, epochs=5, val_every=2), progress=False)
    validated = [r["epoch"] for r in rows(tmp_path / "metrics.csv") if r["val_ap50"] != "nan"]
    assert validated == ["1", "2", "4", "5"]  # the first (there are no weights yet), every second, the last


def test_a_reached_target_ends_the_run_after_two_validations_in_a_row(
    drawn_dataset: Path, tmp_path: Path
) -> None:
    reachable = tiny_config(drawn_dataset, tmp_path / "reached", epochs=6, until_ap50=1e-6)
    result = train(reachable, progress=False)
    assert result.epochs_done == 2 and result.best_epoch in (1, 2)
    never = tiny_config(drawn_dataset, tmp_path / "never", epochs=3, until_ap50=0.5, until_count_mae=-1.0)
    assert train(never, progress=False).epochs_done == 3  # a count error under 0 is never reached


def test_init_fine_tunes_from_weights_with_the_frozen_blocks_fixed(
    tiny_run: Path, drawn_dataset: Path, tmp_path: Path
) -> None:
    init = tiny_run / "weights.pt"
    out = tmp_path / "fine"
    args = ["train", "--data", str(drawn_dataset), "--val", str(drawn_dataset), "--epochs", "1"]
    code = main(
        [*args, "--out", str(out), "--init", str(init), "--freeze-blocks", "2", "--lr", "0.02", *TINY]
    )
    assert code == 0
    before, _ = load_weights(init)
    after, meta = load_weights(out / "weights.pt")
    assert "--init" in meta.recipe["command"] and "--freeze-blocks 2" in meta.recipe["command"]
    frozen = [k for k in before if k.startswith(("backbone.stem.", "backbone.stages.0."))]
    trained = [k for k in before if k.startswith("heads.")]
    assert frozen and trained
    for name in frozen:  # weights and batch-norm statistics alike
        torch.testing.assert_close(after[name], before[name], rtol=2e-3, atol=2e-3)
    moved = max(float((after[k] - before[k]).abs().max()) for k in trained if after[k].is_floating_point())
    assert moved > 1e-2


def test_freezing_keeps_batch_norm_in_eval_mode_and_checks_the_count() -> None:
    from models.net import build_model

    model = build_model("sarm-tiny")
    n_blocks = len(model.backbone.blocks())  # type: ignore[operator]
    with pytest.raises(ValueError, match="freeze"):
        model.freeze_leading_blocks(n_blocks + 1)
    model.freeze_leading_blocks(2)
    model.train()
    stem, first, second = model.backbone.blocks()[:3]  # type: ignore[operator]
    assert not stem.training and not first.training and second.training
    assert not any(p.requires_grad for p in [*stem.parameters(), *first.parameters()])
    assert all(p.requires_grad for p in second.parameters())


def test_init_with_other_attention_exits_2(
    tiny_run: Path, drawn_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    init = str(tiny_run / "weights.pt")
    args = ["train", "--data", str(drawn_dataset), "--val", str(drawn_dataset), "--out", str(tmp_path)]
    assert main([*args, *TINY, "--init", init, "--attention", "cbam"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "weights.pt" in err and "attention" in err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--variant", "nope"], "--variant"),
        (["--input-size", "100"], "--input-size"),
        (["--lr", "0"], "--lr"),
        (["--device", "tpu"], "--device"),
        (["--resume", "/nonexistent/last.pt"], "--resume"),
        (["--init", "/nonexistent/weights.pt"], "--init"),
        (["--freeze-blocks", "-1"], "--freeze-blocks"),
        (["--anchor-ratio", "1"], "--anchor-ratio"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    drawn_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    code = main(
        ["train", "--data", str(drawn_dataset), "--val", str(drawn_dataset), "--out", str(tmp_path), *extra]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err


def test_missing_dataset_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nothing.json"
    assert main(["train", "--data", str(missing), "--val", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nothing.json" in err


def test_malformed_dataset_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(
        '{"images": [{"id": 1, "file_name": "a.jpg"}], "annotations": [{"image_id": 1, "bbox": [1, 2]}]}'
    )
    assert main(["train", "--data", str(bad), "--val", str(bad), "--out", str(tmp_path / "r"), *TINY]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.json" in err and "bbox" in err


def test_train_bench_times_three_settings_and_checks_its_arguments(
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = ["bench", "train", "--variant", "sarm-tiny", "--input-size", "64", "--batch", "2", "--steps", "1"]
    assert main([*args, "--freeze", "2", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    result = json.loads(lines[-1])
    names = ["baseline (NCHW, all blocks trained)", "channels-last", "channels-last, 2 blocks frozen"]
    assert list(result["seconds_per_step"]) == names and list(result["speedup"]) == names
    seconds = result["seconds_per_step"]
    for name in names[1:]:  # each setting's speed-up is the baseline's step time over its own
        assert result["speedup"][name] == pytest.approx(seconds[names[0]] / seconds[name])
    threads = torch.get_num_threads()
    assert (result["variant"], result["input_size"], result["batch"]) == ("sarm-tiny", 64, 2)
    assert result["threads"] == threads
    assert lines[0] == f"training step of sarm-tiny at 64, batch 2, {threads} threads, median of 1 steps"
    rows = {line[:42].strip(): line[42:].split() for line in lines[2:5]}  # the table, one row a setting
    assert list(rows) == names
    for name, (step_s, images_s, speedup) in rows.items():
        assert float(step_s) == pytest.approx(seconds[name], abs=5e-4)
        assert float(images_s) == pytest.approx(2 / seconds[name], rel=0.01, abs=0.01)
        assert speedup == f"{seconds[names[0]] / seconds[name]:.2f}x"
    assert main([*args, "--freeze", "99"]) == 2
    assert "--freeze" in capsys.readouterr().err
