"""read_rs.train: options, progress, resumption identical to an uninterrupted run, and the
refusals read-cli train makes."""

import json

import numpy as np
import pytest

import read_rs

from conftest import TINY


def test_a_trained_model_directory_is_complete(tiny_model, sim_dataset):
    config = json.loads((tiny_model / "config.json").read_text())
    assert config["planner"]["method"] == "read" if "planner" in config else True
    planner = read_rs.Planner.load(tiny_model)
    assert planner.method == "read" and planner.database_len == 6
    assert planner.task == "reach_target" and planner.image_size == (16, 16)
    episode = read_rs.Dataset(sim_dataset)[0]
    assert planner.plan(episode["rgb"], episode["depth"]).motion_camera.shape == (101, 10)


def test_callback_progress_and_the_summary(sim_dataset, tmp_path):
    seen = []
    summary = read_rs.train(
        "read-o", sim_dataset, tmp_path / "m", **{**TINY, "progress": True},
        callback=lambda step, total, loss: seen.append((step, total, loss)),
    )
    assert summary["method"] == "read-o" and summary["steps"] == summary["total_steps"] == 4
    assert summary["database_len"] == 6 and np.isfinite(summary["final_loss"])
    assert [s for s, _, _ in seen] == [1, 2, 3, 4] and all(t == 4 for _, t, _ in seen)
    assert read_rs.Planner.load(tmp_path / "m").method == "read-o"


def test_an_interrupted_run_resumes_to_the_same_weights(sim_dataset, tmp_path):
    options = {**TINY, "steps": 6, "vae_steps": 4, "checkpoint_every": 2}
    read_rs.train("read", sim_dataset, tmp_path / "whole", **options)

    def stop_at_five(step, total, loss):
        if step == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        read_rs.train("read", sim_dataset, tmp_path / "cut", callback=stop_at_five, **options)
    assert not (tmp_path / "cut").exists()
    assert (tmp_path / ".cut.checkpoint.safetensors").is_file()
    # Starting again without resume would throw the checkpoint away: refused.
    with pytest.raises(read_rs.InvalidInputError, match="resume=True"):
        read_rs.train("read", sim_dataset, tmp_path / "cut", **options)
    summary = read_rs.train("read", sim_dataset, tmp_path / "cut", resume=True, **options)
    assert summary["steps"] == 5 and summary["total_steps"] == 10
    assert not (tmp_path / ".cut.checkpoint.safetensors").exists()
    for name in ("vae.safetensors", "reverse.safetensors", "database.safetensors"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "cut" / name).read_bytes(), name


def test_refusals(sim_dataset, tmp_path):
    with pytest.raises(read_rs.InvalidInputError, match="method"):
        read_rs.train("read-x", sim_dataset, tmp_path / "m", **TINY)
    with pytest.raises(read_rs.InvalidInputError, match="recipe"):
        read_rs.train("read", sim_dataset, tmp_path / "m", recipe="slow", **TINY)
    with pytest.raises(read_rs.InvalidInputError, match="nothing would be trained"):
        read_rs.train("read", sim_dataset, tmp_path / "m", **{**TINY, "steps": 0, "vae_steps": 0})
    with pytest.raises(read_rs.FileError, match="no checkpoint"):
        read_rs.train("read", sim_dataset, tmp_path / "m", resume=True, **TINY)
    with pytest.raises(read_rs.FileError):
        read_rs.train("read", tmp_path / "absent", tmp_path / "m", **TINY)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(read_rs.FileError, match="busy"):
        read_rs.train("read", sim_dataset, tmp_path / "busy", **TINY)
    assert (tmp_path / "busy" / "notes.txt").read_text() == "mine"


def test_a_recipe_is_the_schedule_xtask_trains_with(sim_dataset, tmp_path):
    seen = []

    def stop(step, total, loss):
        seen.append(total)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        read_rs.train("read", sim_dataset, tmp_path / "q", preset="tiny", recipe="quick",
                      progress=False, callback=stop)
    assert seen == [4800 + 1200]


def test_validation_chooses_the_weights_as_read_cli_does(sim_dataset, test_dataset, tmp_path):
    # test_dataset's seeds (1000..) are disjoint from the training set's: a held-out split.
    options = {**TINY, "steps": 4, "validate_every": 1, "inference_steps": 2}
    summary = read_rs.train("read", sim_dataset, tmp_path / "m", validation=test_dataset,
                            select="best", **options)
    assert summary["chosen"] and "validation" in summary["chosen"], summary
    assert (tmp_path / "m" / "validation.json").is_file()
    assert summary["kept_beside"] in (None, "last")
    if summary["kept_beside"]:
        assert read_rs.Planner.load(tmp_path / "m" / "last").method == "read"
    # The training data is no validation split, and best-success needs simulated validation.
    with pytest.raises(read_rs.InvalidInputError, match="shares seed"):
        read_rs.train("read", sim_dataset, tmp_path / "n", validation=sim_dataset, **options)
    with pytest.raises(read_rs.InvalidInputError, match='select="best-success" needs'):
        read_rs.train("read", sim_dataset, tmp_path / "n", validation=test_dataset,
                      select="best-success", **options)
    with pytest.raises(read_rs.InvalidInputError, match="lambda_ sets READ's IR-SDE"):
        read_rs.train("ddpm", sim_dataset, tmp_path / "n", lambda_=0.3, **TINY)
    with pytest.raises(read_rs.InvalidInputError, match="lr_schedule"):
        read_rs.train("read", sim_dataset, tmp_path / "n", lr_schedule="linear", **TINY)


def test_the_same_run_from_python_and_read_cli_writes_the_same_weights(sim_dataset, tmp_path, read_cli):
    import subprocess

    options = dict(preset="tiny", steps=3, vae_steps=2, batch_size=2, ema=0.9, warmup_steps=1,
                   experimental={"clean_start_fraction": 0.5, "augment_shift": 1}, seed=4)
    read_rs.train("read", sim_dataset, tmp_path / "py", progress=False, **options)
    subprocess.run(
        [read_cli, "train", "--method", "read", "--data", str(sim_dataset), "--out",
         str(tmp_path / "cli"), "--preset", "tiny", "--train-steps", "3", "--vae-steps", "2",
         "--batch-size", "2", "--ema", "0.9", "--warmup-steps", "1",
         "--experimental", "clean_start_fraction=0.5", "--experimental", "augment_shift=1",
         "--seed", "4",
         "--quiet"],
        check=True, capture_output=True,
    )
    for name in ("config.json", "vae.safetensors", "reverse.safetensors", "database.safetensors"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name


def test_importing_read_rs_turns_candles_barrier_pool_off_unless_the_caller_chose():
    import os
    import subprocess
    import sys

    def seen(**env):
        clean = {k: v for k, v in os.environ.items() if k != "CANDLE_NUM_THREADS"}
        probe = "import os, read_rs; print(os.environ['CANDLE_NUM_THREADS'])"
        out = subprocess.run([sys.executable, "-c", probe], env={**clean, **env},
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()

    assert seen() == "1"
    assert seen(CANDLE_NUM_THREADS="3") == "3"


def test_shards_are_recorded_and_refused_for_the_baselines(sim_dataset, tmp_path):
    read_rs.train("read", sim_dataset, tmp_path / "m", shards=2, **TINY)
    config = json.loads((tmp_path / "m" / "config.json").read_text())
    assert config["train"]["shards"] == 2
    with pytest.raises(read_rs.InvalidInputError, match="shards"):
        read_rs.train("ddpm", sim_dataset, tmp_path / "d", shards=2, **TINY)
    with pytest.raises(read_rs.InvalidInputError, match="batch size"):
        read_rs.train("read", sim_dataset, tmp_path / "b", shards=3, **TINY)


def test_every_training_config_field_has_a_keyword(sim_dataset, tmp_path):
    import inspect

    keywords = inspect.signature(read_rs.train).parameters
    routes = dict(read_rs.train_config_routes())
    for field, names in routes.items():
        for name in names:
            assert name in keywords, f"{field}: no keyword {name}"
    # The table names every field a model records.
    read_rs.train("read", sim_dataset, tmp_path / "m", **TINY)
    train = json.loads((tmp_path / "m" / "config.json").read_text())["train"]
    optional = {"ema_decay", "vae_kl_weight", "shards"}  # left out at their defaults
    assert set(train) <= set(routes) and set(routes) - set(train) <= optional, train.keys()


def test_experiments_are_set_by_name_and_old_keywords_say_where_they_went(sim_dataset, tmp_path):
    read_rs.train("read", sim_dataset, tmp_path / "m", experimental={"augment_shift": 1}, **TINY)
    train = json.loads((tmp_path / "m" / "config.json").read_text())["train"]
    assert train["experimental"]["augment_shift"] == 1
    with pytest.raises(read_rs.InvalidInputError, match="experimental.no_such"):
        read_rs.train("read", sim_dataset, tmp_path / "n", experimental={"no_such": 1}, **TINY)
    with pytest.raises(read_rs.InvalidInputError, match="augment_shift"):
        read_rs.train("read", sim_dataset, tmp_path / "n", experimental={"augment_shift": 0.5},
                      **TINY)
    with pytest.raises(read_rs.InvalidInputError, match='is now experimental='):
        read_rs.train("read", sim_dataset, tmp_path / "n", clean_start_fraction=0.5, **TINY)


@pytest.mark.parametrize("keyword", ["own_prediction_fraction", "depth_loss_weight",
                                     "contact_loss_weight", "vae_standardise", "vae_linear",
                                     "reverse_standardise", "residual_decoding"])
def test_retired_keywords_are_refused_naming_what_happened(sim_dataset, tmp_path, keyword):
    with pytest.raises(read_rs.InvalidInputError, match=f"{keyword} was retired"):
        read_rs.train("read", sim_dataset, tmp_path / "m", **{keyword: True}, **TINY)
    assert not (tmp_path / "m").exists()
    with pytest.raises(TypeError, match="unexpected keyword argument 'no_such_option'"):
        read_rs.train("read", sim_dataset, tmp_path / "m", no_such_option=1, **TINY)
