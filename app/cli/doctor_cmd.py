"""``python -m app doctor --profile P [--move] [--json]``: check every device of a cell (run it first).

For the arm, the gripper and the camera: reachable or not (and why), what it is (versions, product code)
and its state (arm: robot mode, safety status, program, TCP pose; gripper: width and status bits; camera:
mode, frame age and rate over about a second). ``--move`` adds a tiny safe motion: the TCP 5 mm up and back,
the gripper open, closed a little and open again. Exit code 1 when any device fails, each with its message.
"""

from __future__ import annotations

import argparse

from app.cli.output import add_common, emit
from app.config import load_profile
from app.doctor import DeviceCheck, DoctorReport, run_doctor


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "doctor", help="check every device of a profile (add --move for a tiny test motion)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )  # fmt: skip
    add_common(parser)
    parser.add_argument(
        "--move", action="store_true", help="move the TCP 5 mm up and back, and open/close the gripper"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    report = run_doctor(profile, move=args.move)
    return emit(args, report.to_dict(), human_report(report))


def human_report(report: DoctorReport) -> str:
    cell = "twin" if report.kind == "sim" else "real cell"
    lines = [f"doctor: profile {report.profile} ({cell}){', with test motion' if report.moved else ''}"]
    for check in report.devices:
        verdict = "OK  " if check.ok else "FAIL"
        lines.append(f"  {check.device:<8} {verdict}  {check.address}: {_summary(check)}")
        if not check.ok:
            lines.append(f"           {check.message}")
    lines.append("all devices OK" if report.ok else "some devices FAILED: fix them before using this cell")
    return "\n".join(lines)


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
