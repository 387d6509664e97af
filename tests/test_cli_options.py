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
