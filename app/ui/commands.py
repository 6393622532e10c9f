"""The actions of the operator UI: which pane owns each key, and the command palette's entries."""

from __future__ import annotations

from app.ui.keys import STOP_KEYS_TEXT

PANE_OF_ACTION = {
    "jog": "cell",
    "step": "cell",
    "gripper": "cell",
    "free_drive": "cell",
    "doctor": "cell",
    "save_p0": "teach",
    "p0_from_object": "teach",
    "collect_start": "collect",
    "collect_resume": "collect",
    "collect_check": "collect",
    "train_start": "train",
    "trial_one": "trials",
    "trial_batch": "trials",
    "trial_log": "trials",
}

_AXES = (("x", "x"), ("y", "y"), ("z", "z"), ("yaw", "yaw"))


def palette_entries(profile_kind: str) -> list[tuple[str, str, str]]:
    """(title, help, action) for every action, in the order an operator looks for them."""
    entries = [("STOP motion", f"Halt every motion now ({STOP_KEYS_TEXT}, any pane, any focus)", "stop")]
    for pane_id, title in (("cell", "Cell"), ("teach", "Teach"), ("collect", "Collect"), ("train", "Train"),
                           ("trials", "Trials"), ("logs", "Logs")):  # fmt: skip
        entries.append((f"Show {title}", f"Switch to the {title} pane", f"show('{pane_id}')"))
    for axis, name in _AXES:
        for sign, word in ((1, "+"), (-1, "-")):
            entries.append((f"Jog {name}{word}", f"Move the TCP one step {word}{name} (Cell pane step size)",
                            f"jog('{axis}', {sign})"))  # fmt: skip
    entries += [
        ("Jog step smaller", "Halve-ish the jog step ([)", "step(-1)"),
        ("Jog step larger", "Enlarge the jog step (])", "step(1)"),
        ("Open gripper", "Open to gripper.open_width_mm", "gripper(True)"),
        ("Close gripper", "Close with gripper.grip_force_n", "gripper(False)"),
        ("Toggle free drive", "Hand-guide the real arm (the twin holds still)", "free_drive"),
        ("Run doctor", "Check every device of the open cell (python -m app doctor)", "doctor(False)"),
        (
            "Run doctor with test moves",
            "Checks plus the arm 5 mm up and back and the gripper",
            "doctor(True)",
        ),
        ("Save P0", "Teach P0 of the Teach pane's object from the current pose", "save_p0"),
        ("Start collection", "Collect with the Collect pane's family and size", "collect_start"),
        ("Resume collection", "Continue the run chosen on the Collect pane", "collect_resume"),
        ("Check dataset", "dataset check of the run chosen on the Collect pane", "collect_check"),
        ("Start training", "Train on the datasets selected on the Train pane", "train_start"),
        ("Run one trial", "One coarse-to-fine grasp trial", "trial_one"),
        ("Run trial batch", "A batch of trials (size on the Trials pane)", "trial_batch"),
        ("Open trial log", "Show the trial log file of the Trials pane", "trial_log"),
        ("Dry run on the twin", "A real profile's twin (w again: back): same paths, no robot", "dry_run"),
        ("Quit safely", "Stop jobs and the arm, close camera, gripper, arm; then exit", "quit"),
    ]
    if profile_kind == "sim":
        entries.insert(-1, ("P0 above the object (twin)", "Teach P0 from the twin's true object pose",
                            "p0_from_object"))  # fmt: skip
    return entries
