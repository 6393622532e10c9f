"""``python -m app doctor --profile P [--move] [--camera-latency] [--json]``: check every device of a cell.

For the arm, the gripper and the camera: reachable or not (and why), what it is (versions, product code)
and its state (arm: robot mode, safety status, program, TCP pose; gripper: width and status bits; camera:
mode, frame age and rate over about a second, its controls as asked for and as read back, and warnings
such as autofocus left on). ``--move`` adds a tiny safe motion: the TCP 5 mm up and back, the gripper
open, closed a little and open again. ``--camera-latency`` sways the TCP a few mm, measures the delay
from exposure to a frame's timestamp and writes it as ``camera.latency_s`` into the profile file (a
shipped profile under profiles/ is left as it is: the line to add is printed). Exit code 1 when any
device fails, each with its message.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from app.cli.output import add_common, emit
from app.config import load_profile
from app.config.loader import PROFILES_DIR
from app.doctor import DeviceCheck, DoctorReport, run_doctor
from app.errors import AppError
from app.hw.camera_sources import V4L2_AUTO_EXPOSURE

SECTION = re.compile(r"^\s*\[([^\]]+)\]")
SWITCHES = ("autofocus", "auto_white_balance")
LATENCY_KEY = re.compile(r"^(\s*latency_s\s*=\s*)([^#\s]+)(.*)$")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "doctor", help="check every device of a profile (add --move for a tiny test motion)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )  # fmt: skip
    add_common(parser)
    parser.add_argument(
        "--move", action="store_true", help="move the TCP 5 mm up and back, and open/close the gripper"
    )
    parser.add_argument(
        "--camera-latency", action="store_true",
        help="sway the TCP a few mm, measure the camera's capture latency and write camera.latency_s",
    )  # fmt: skip
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    report = run_doctor(profile, move=args.move, camera_latency=args.camera_latency)
    result = report.to_dict()
    notes: list[str] = []
    latency = next((c.latency for c in report.devices if c.latency is not None), None)
    if latency is not None and latency["ok"]:
        result["latency_saved"], note = save_latency(Path(report.source_path), latency["latency_s"])
        notes.append(note)
    return emit(args, result, "\n".join([human_report(report), *notes]))


def human_report(report: DoctorReport) -> str:
    cell = "twin" if report.kind == "sim" else "real cell"
    lines = [f"doctor: profile {report.profile} ({cell}){', with test motion' if report.moved else ''}"]
    for check in report.devices:
        verdict = "OK  " if check.ok else "FAIL"
        lines.append(f"  {check.device:<8} {verdict}  {check.address}: {_summary(check)}")
        lines += _controls_lines(check) + [f"           warning: {w}" for w in check.warnings]
        if check.latency is not None:
            lines.append("           " + _latency_line(check.latency))
        if not check.ok:
            lines.append(f"           {check.message}")
    lines.append("all devices OK" if report.ok else "some devices FAILED: fix them before using this cell")
    return "\n".join(lines)


def _controls_lines(check: DeviceCheck) -> list[str]:
    controls = check.info.get("controls")
    if not controls:
        return []
    shown = []
    for key, c in controls.items():
        back = _control_text(key, c["read_back"])
        shown.append(
            f"{key} {_control_text(key, c['requested'])}" + ("" if c["took"] else f" (reads {back})")
        )
    return ["           controls: " + ", ".join(shown)]


def _control_text(key: str, value: float | None) -> str:
    """A control's value as an operator reads it: switches on/off (auto exposure from its V4L2 menu)."""
    if value is None:
        return "?"
    if key == "auto_exposure":
        return {V4L2_AUTO_EXPOSURE[True]: "on", V4L2_AUTO_EXPOSURE[False]: "off"}.get(value, f"{value:g}")
    if key in SWITCHES:
        return {1.0: "on", 0.0: "off"}.get(value, f"{value:g}")
    return f"{value:g}"


def _latency_line(latency: dict) -> str:
    return (
        f"capture latency {latency['latency_s'] * 1e3:.1f} ms (fit R^2 {latency['quality']:.3f} over "
        f"{latency['frames']} frames, {latency['px_per_mm']:.2f} px per mm of sway)"
    )


def _summary(check: DeviceCheck) -> str:
    i = check.info
    if not check.reachable:
        return "unreachable"
    parts: list[str] = []
    if check.device == "arm" and "robot_mode" in i:
        xyz = ", ".join(f"{v:.4f}" for v in i["tcp_pose_in_base"][:3])
        program = "program running" if i["program_running"] else "no program"
        parts += [i["robot_mode"], i["safety_status"], program, f"TCP [{xyz}] m"]
        parts += [i[k] for k in ("model", "polyscope") if i.get(k)]
    elif check.device == "gripper" and "width_mm" in i:
        ident = " ".join(str(i[k]) for k in ("product", "firmware") if k in i)
        parts += [p for p in (ident, f"width {i['width_mm']:.1f} mm", i.get("status_bits", "")) if p]
    elif check.device == "camera" and "rate_fps" in i:
        parts += [i["mode"], f"{i['rate_fps']:.1f} fps", f"newest frame {i['frame_age_ms']:.0f} ms old"]
    if check.move is not None:
        stops = check.move.get("watchdog_stops", 0)
        note = f" after {stops} control-loop watchdog stop(s): this PC is loaded" if stops else ""
        parts.append("test motion " + ("OK" if check.move["ok"] else "FAILED") + note)
    return ", ".join(parts) or "reachable"


# --- writing camera.latency_s ----------------------------------------------------------------------------


def save_latency(path: Path, latency_s: float) -> tuple[bool, str]:
    """Write ``camera.latency_s`` into the profile file at ``path``, comments and layout kept; a shipped
    profile (profiles/) or a file that cannot be written is left as it is. (saved, what to tell the user)."""
    line = f"latency_s = {latency_s:.4f}"
    if path.resolve().parent == PROFILES_DIR.resolve():
        return False, (
            f"{path} is a shipped profile and is left as it is: add `{line}` under [camera] in your own "
            f"profile (one that extends it)"
        )
    try:
        original = path.read_text()
        path.write_text(with_latency(original, latency_s))
    except OSError as exc:
        return False, f"could not write {path} ({exc}): add `{line}` under its [camera] yourself"
    try:
        load_profile(path)  # the edit must leave a valid profile
    except AppError as exc:
        path.write_text(original)
        return False, f"writing {path} broke it ({exc}), so it was restored: add `{line}` under [camera]"
    return True, f"wrote camera.{line} into {path}"


def with_latency(text: str, latency_s: float) -> str:
    """``text`` (a profile's TOML) with its [camera] ``latency_s`` set: the key's value replaced where it
    is (its comment kept), else the key added after [camera]'s last line, else a [camera] table appended."""
    value = f"{latency_s:.4f}"
    lines = text.splitlines(keepends=True)
    section, last_key = "", None
    for i, line in enumerate(lines):
        header = SECTION.match(line)
        if header:
            section = header.group(1).strip()
            last_key = i if section == "camera" else last_key  # an empty [camera] takes it after its header
            continue
        if section != "camera":
            continue
        match = LATENCY_KEY.match(line.rstrip("\r\n"))
        if match:
            lines[i] = match.group(1) + value + match.group(3) + line[len(line.rstrip("\r\n")) :]
            return "".join(lines)
        if line.strip() and not line.lstrip().startswith("#"):
            last_key = i
    if last_key is not None:
        lines.insert(last_key + 1, f"latency_s = {value}\n")
        return "".join(lines)
    tail = "" if not text or text.endswith("\n") else "\n"
    return f"{text}{tail}\n[camera]\nlatency_s = {value}\n"
