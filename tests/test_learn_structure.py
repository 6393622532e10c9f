"""Structure of the training code: train.py and trainstate.py import each other in one direction only,
and the loss has a single definition, checked here on numbers worked by hand."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch

from app.learn.loss import pose_loss

LEARN = Path(__file__).resolve().parents[1] / "app" / "learn"


def _imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-level and TYPE_CHECKING imports too)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)  # from app.learn import x
    return found


def test_train_and_trainstate_do_not_import_each_other_both_ways():
    train = _imported_modules(LEARN / "train.py")
    trainstate = _imported_modules(LEARN / "trainstate.py")
    assert "app.learn.trainstate" in train  # the direction that stays
    assert "app.learn.train" not in trainstate


@pytest.mark.parametrize("module", ["train.py", "trainstate.py"])
def test_the_loss_is_not_written_out_again(module):
    names = {
        n.id
        for n in ast.walk(ast.parse((LEARN / module).read_text(encoding="utf-8")))
        if isinstance(n, ast.Name)
    }
    assert "pose_loss" in names
    assert "rotation_loss" not in names


def test_pose_loss_by_hand():
    t_pred = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    t_target = torch.zeros(2, 3)
    q_pred = torch.tensor([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    q_target = torch.tensor([[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    # sample 1: t MSE 14/3, rotation 0 (-q is q); sample 2: t 0, rotation (1 + 1) / 4 = 0.5, x weight 2
    loss = pose_loss(t_pred, q_pred, t_target, q_target, "quat", 2.0)
    assert loss.shape == ()
    assert float(loss) == pytest.approx((14.0 / 3.0 + 1.0) / 2.0)


def test_pose_loss_yaw_head_by_hand():
    # (sin, cos) off by 90 degrees: MSE (1 + 1) / 2 = 1, scaled by 2/16 to the quaternion's scale
    loss = pose_loss(
        torch.zeros(1, 3),
        torch.tensor([[0.0, 1.0]]),
        torch.zeros(1, 3),
        torch.tensor([[1.0, 0.0]]),
        "yaw",
        8.0,
    )
    assert float(loss) == pytest.approx(1.0)
