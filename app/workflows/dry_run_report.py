"""The dry run's findings from a :class:`~app.workflows.dry_run_record.Recording`: reach, joint limits,
closeness to the UR5e's singularities, the safety box, table contacts and the cell-clock duration, as a
JSON-able dict and as the operator's text."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.config.schema import SafetyConfig
from app.kinematics import DH_D, JOINT_LIMITS_RAD, forward_all
from app.workflows.dry_run_record import Recording

JOINT_NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
MAX_JACOBIAN_SAMPLES = 1500  # the smallest singular value on a subsample: enough to find the minimum
# Closer than these is worth a look before the real run (the twin's IK refuses far closer).
JOINT_MARGIN_WARN_DEG = 10.0
SINGULAR_WARN = {"wrist_sin_q5": 0.1, "elbow_sin_q3": 0.1, "shoulder_margin_m": 0.05}


def box_limits(safety: SafetyConfig) -> tuple[np.ndarray, np.ndarray]:
    """The TCP box the safety filter enforces, its floor folded into the lower z bound."""
    lo, hi = np.array(safety.workspace_min_m, dtype=float), np.array(safety.workspace_max_m, dtype=float)
    lo[2] = max(lo[2], safety.min_tcp_height_m)
    return lo, hi


def outside_box(points: np.ndarray, safety: SafetyConfig) -> np.ndarray:
    """Per point (n, 3): True where it lies outside the box or below the floor."""
    lo, hi = box_limits(safety)
    pts = np.atleast_2d(points)
    return np.any((pts < lo - 1e-9) | (pts > hi + 1e-9), axis=1)


def joint_limit_margins(joints: np.ndarray) -> dict[str, Any]:
    """Per joint the closest approach to either limit (deg) over the run."""
    lo, hi = JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]
    margin = np.minimum(joints - lo, hi - joints).min(axis=0)
    return {name: round(float(np.degrees(m)), 2) for name, m in zip(JOINT_NAMES, margin, strict=True)}


def _jacobian(q: np.ndarray) -> np.ndarray:
    """The 6x6 geometric Jacobian of the flange (linear rows first) from the DH frames."""
    frames = [np.eye(4), *forward_all(q)]
    p_end = frames[-1][:3, 3]
    cols = []
    for t in frames[:-1]:
        z, p = t[:3, 2], t[:3, 3]
        cols.append(np.concatenate([np.cross(z, p_end - p), z]))
    return np.column_stack(cols)


def singularity_measures(joints: np.ndarray) -> dict[str, float]:
    """The smallest value over the run of each UR5e singular condition (0 = singular): |sin q5| (wrist:
    joints 4 and 6 aligned), |sin q3| (elbow stretched or folded), the wrist centre's distance from the
    base axis beyond d4 (shoulder), and the Jacobian's smallest singular value."""
    q = np.atleast_2d(joints)
    step = max(1, len(q) // MAX_JACOBIAN_SAMPLES)
    sub = q[::step]
    sigma = min(float(np.linalg.svd(_jacobian(row), compute_uv=False)[-1]) for row in sub)
    shoulder = min(_shoulder_margin(row) for row in sub)
    return {
        "wrist_sin_q5": round(float(np.min(np.abs(np.sin(q[:, 4])))), 4),
        "elbow_sin_q3": round(float(np.min(np.abs(np.sin(q[:, 2])))), 4),
        "shoulder_margin_m": round(shoulder, 4),
        "jacobian_min_singular_value": round(sigma, 4),
    }


def _shoulder_margin(q: np.ndarray) -> float:
    flange = forward_all(q)[-1]
    wrist = flange[:3, 3] - DH_D[5] * flange[:3, 2]
    return float(np.hypot(wrist[0], wrist[1]) - DH_D[3])


def joint_findings(joints: np.ndarray) -> tuple[dict[str, Any], list[str]]:
    """Joint-limit margins and singular measures with a warning for each that comes close."""
    if len(joints) == 0:
        return {"joint_limit_margin_deg": {}, "singularity": {}}, ["the arm never moved on the twin"]
    margins, singular = joint_limit_margins(joints), singularity_measures(joints)
    warnings = [
        f"joint {name} came within {m:.1f} deg of its limit" for name, m in margins.items()
        if m < JOINT_MARGIN_WARN_DEG
    ]  # fmt: skip
    warnings += [
        f"close to a singularity: {key} = {singular[key]} (below {limit})"
        for key, limit in SINGULAR_WARN.items()
        if singular[key] < limit
    ]
    return {"joint_limit_margin_deg": margins, "singularity": singular}, warnings


def recording_findings(rec: Recording, safety: SafetyConfig) -> dict[str, Any]:
    """Reach, box, contacts and duration of what the twin ran."""
    setpoints = np.array(rec.setpoints).reshape(-1, 6)
    outside = int(outside_box(setpoints[:, :3], safety).sum()) if len(setpoints) else 0
    lo, hi = box_limits(safety)
    return {
        "duration_cell_s": round(rec.end_s - rec.start_s, 3),
        "setpoints": len(setpoints),
        "reach": {
            "ik_failures": rec.ik_failure_count,
            "first": [e.to_json() for e in rec.ik_failures],
        },
        "box": {
            "min_m": lo.round(4).tolist(),
            "max_m": hi.round(4).tolist(),
            "refused": rec.refusal_count,
            "refusals": [e.to_json() for e in rec.refusals],
            "clamped": rec.clamped,
            "sent_outside": outside,
        },
        "table_contacts": {
            "periods": rec.contact_periods,
            "first_t_s": None if rec.contact_first_s is None else round(rec.contact_first_s, 4),
            "geoms": sorted(rec.contact_geoms),
            "deepest_mm": round(-1e3 * rec.deepest_contact_m, 2),
        },
    }


def problems_of(report: dict[str, Any]) -> list[str]:
    """What makes the dry run fail: each line names the problem."""
    out = []
    if report.get("error"):
        out.append(f"the run stopped: {report['error']}")
    if report["reach"]["ik_failures"]:
        out.append(f"{report['reach']['ik_failures']} setpoints out of the arm's reach (IK failed)")
    box = report["box"]
    if box["refused"]:
        out.append(f"{box['refused']} setpoints refused by the safety filter (see box.refusals)")
    planned = report.get("planned", {})
    if planned.get("outside_box"):
        out.append(f"{len(planned['outside_box'])} planned poses outside the safety box (see planned)")
    if planned.get("out_of_reach"):
        out.append(f"{len(planned['out_of_reach'])} planned poses out of reach (see planned)")
    if report["table_contacts"]["periods"]:
        geoms = ", ".join(report["table_contacts"]["geoms"])
        out.append(f"the arm or gripper touched the table ({geoms})")
    return out


def human_text(report: dict[str, Any]) -> str:
    """The operator's summary of a dry run report."""
    box, reach, touch = report["box"], report["reach"], report["table_contacts"]
    lines = [
        f"dry run of `{report['command']}` for {report['object']} on the twin of profile "
        f"{report['profile']}: {'OK' if report['ok'] else 'PROBLEMS'}",
        f"  P0: {report['p0']['source']}",
        f"  outcome: {report['outcome']}",
        f"  duration: {report['duration_cell_s']:.1f} s on the cell clock, {report['setpoints']} setpoints",
        f"  reach: {reach['ik_failures']} IK failures",
        f"  box {box['min_m']} .. {box['max_m']} m: {box['refused']} refused, {box['clamped']} clamped",
        f"  table contacts: {touch['periods']} periods"
        + (f" ({', '.join(touch['geoms'])})" * bool(touch["geoms"])),
    ]
    for event in box["refusals"][:3]:
        lines.append(f"    refused at t={event['t_s']} s: {event['why']}")
    for event in reach["first"][:3]:
        lines.append(f"    out of reach at t={event['t_s']} s: {event['why']}")
    lines += _joint_lines(report)
    lines += [f"  planned: {line}" for line in report.get("planned", {}).get("text", [])]
    lines += [f"  warning: {w}" for w in report["warnings"]]
    lines += [f"  problem: {p}" for p in report["problems"]]
    lines += [f"  twin ignores: {w}" for w in report["twin_ignores"]]
    lines.append(f"  written: {report['files']['report']} and {report['files']['plot']}")
    return "\n".join(lines)


def _joint_lines(report: dict[str, Any]) -> list[str]:
    margins, singular = report["joint_limit_margin_deg"], report["singularity"]
    if not margins:
        return []
    closest = min(margins, key=lambda k: margins[k])
    return [
        f"  joint limits: closest {closest} {margins[closest]:.1f} deg from its limit; all: "
        + ", ".join(f"{k} {v:.0f}" for k, v in margins.items()),
        "  singularity (0 = singular): " + ", ".join(f"{k} {v}" for k, v in singular.items()),
    ]
