"""The command line reaches what the notebooks do: the validation share of a split, per-object scores, predictions."""
import json

import numpy as np
import pandas as pd
import pytest

from ymlab.__main__ import build_parser, main
from ymlab.analysis import accuracy_by, accuracy_summary, object_kind
from ymlab.dataset import load_index
from ymlab.training import preset, split_rows


def test_train_takes_the_validation_share_the_notebooks_use(tiny_dataset):
    args = build_parser().parse_args(["train", str(tiny_dataset), "--split", "grasp", "--test-split", "--val-fraction", "0.25"])
    assert args.val_fraction == 0.25
    index = load_index(tiny_dataset)
    tr, va, te = split_rows(index, preset("cpu", split="grasp", test_split=True, val_fraction=0.25))
    grasps = lambda rows: index.iloc[rows].groupby(["object", "grasp_id"]).ngroups  # noqa: E731
    assert (grasps(tr), grasps(va), grasps(te)) == (2, 1, 1)  # 4 grasps: 25 % each for validation and test


def test_evaluate_by_object_and_predictions(tiny_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--out", str(run)]) == 0
    capsys.readouterr()
    out = tmp_path / "p.csv"
    assert main(["evaluate", str(run), str(tiny_dataset), "--by", "object", "--predictions", str(out)]) == 0
    line = json.loads(capsys.readouterr().out)
    p = pd.read_csv(out)
    assert len(p) == line["samples"] == 24 and set(line["groups"]) == {"lemon", "orange"}
    for name, group in line["groups"].items():
        rows = p[p.object == name]
        assert group["samples"] == len(rows) == 12
        assert group["95 % (%)"] == pytest.approx(accuracy_summary(rows)["95 % (%)"], rel=1e-6)  # the CSV keeps 9 digits
        signed = np.median((rows.E_pred_pa - rows.E_true_pa) / rows.E_true_pa * 100)
        assert group["median signed (%)"] == pytest.approx(signed, rel=1e-6)
    grasps = accuracy_by(p, "grasp")
    assert set(grasps) == {"lemon/0", "lemon/1", "orange/0", "orange/1"} and sum(g["samples"] for g in grasps.values()) == 24


def test_kinds_are_the_family_prefix():
    assert [object_kind(n) for n in ("tube-7", "lemon", "my-part", "blob-12")] == ["tube", "lemon", "my-part", "blob"]


def test_train_starts_from_an_earlier_runs_configuration_and_sets_any_field(tmp_path, capsys):
    """``train --config run/config.json`` reads the run's TrainConfig back field for field (tuples too), ``--set``
    reaches every field of the dataclass, and a field it does not have is refused by name before any training."""
    import dataclasses
    import json

    from ymlab.__main__ import _set_fields, main
    from ymlab.training import TrainConfig, preset, train_config_from_json, train_config_with

    config = preset("cpu", split="object", holdout_object=("lemon", "orange"), test_split=True, val_fraction=0.1, tactile=True,
                    augment_mirror=True, weight_decay=1e-3, seed=4)
    (tmp_path / "config.json").write_text(json.dumps({"train": dataclasses.asdict(config), "dataset": {}}))
    assert train_config_from_json(tmp_path / "config.json") == config
    (tmp_path / "fields.json").write_text(json.dumps({"epochs": 3, "lr": 5e-4}))
    assert train_config_from_json(tmp_path / "fields.json") == TrainConfig(epochs=3, lr=5e-4)
    changes = _set_fields(["lr=5e-4", "holdout_object=[\"banana\"]", "sensors=robot", "split_seed=null", "augment_mirror=true"])
    assert changes == {"lr": 5e-4, "holdout_object": ["banana"], "sensors": "robot", "split_seed": None, "augment_mirror": True}
    assert train_config_with(config, changes).holdout_object == ("banana",)
    assert {f.name for f in dataclasses.fields(TrainConfig)} >= {"lr", "weight_decay", "lr_schedule", "batch_size", "train_objects"}
    for args, message in ((["--set", "learning_rate=1"], "unknown training field"), (["--set", "lr"], "is not FIELD=VALUE"),
                          (["--config", str(tmp_path / "missing.json")], "not a readable JSON"), (["--set", "lr=-1"], "lr must be positive")):
        assert main(["train", str(tmp_path), "--out", str(tmp_path / "run"), *args]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_run_of_notebooks_records_itself_after_every_notebook(tmp_path):
    """The run record (what, commit, machine, each notebook's seconds) is written as each notebook finishes, so a run
    cut short keeps what it finished, and names a notebook that failed."""
    import json

    from ymlab.runner import run_notebooks, write_run_record

    record = tmp_path / "record.json"
    summary = run_notebooks(tmp_path / "run", quick=True, only=["01"], record=(record, "a test"))
    r = json.loads(record.read_text())
    assert r["what"] == "a test" and r["failed"] is None and set(r["notebook_seconds"]) == {"01_linear_elasticity"}
    assert r["notebook_seconds"]["01_linear_elasticity"] == summary["01_linear_elasticity"]["seconds"] <= r["wall_seconds"]
    assert "cores" in r["machine"] and r["commit"] != "" and r["finished_utc"].endswith("+00:00")
    write_run_record(record, "a test", summary, 1.0, failed="02_objects_and_meshes")
    assert json.loads(record.read_text())["failed"] == "02_objects_and_meshes"
