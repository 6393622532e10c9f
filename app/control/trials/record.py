"""One trial log line as a typed value: :class:`TrialRecord`, with its stages as :class:`TrialStage`.

The runner builds one per trial; :meth:`TrialRecord.to_json` is what the log writes (format
``c2f-trial/2``: the keys of ``/1``, in their order, then ``mode`` and ``accuracy``; a ``/1`` line read
back is the vision mode with accuracy unknown, and writes back as it was), and
:meth:`TrialRecord.from_json` reads a line back and checks every field: a malformed line is a
DatasetError naming the file, the line and the field. Keys this version does not know are kept
(``extra``) and written back after the known ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

from app.control.grasping import STAGE_KEYS, FailureKind, StageRecord
from app.errors import DatasetError

TRIAL_RECORD_FORMAT = "c2f-trial/2"  # /2 adds mode and accuracy at the end of /1's keys
READABLE_FORMATS = ("c2f-trial/1", TRIAL_RECORD_FORMAT)
OUTCOMES = ("success", "failure", "cancelled")
STAGE_ERROR_KEYS = ("planar_error_m", "height_error_m", "yaw_error_rad")


class _Fields:
    """The fields of one JSON object, each read once and checked; errors name ``where`` and the field."""

    def __init__(self, data: Any, where: str, path: str = "") -> None:
        self.where, self.path = where, path
        if not isinstance(data, dict):
            what = f"field {path!r}" if path else "the line"
            raise DatasetError(f"{where}: {what} is {_json_type(data)}, not a JSON object: {_ADVICE}")
        self.data: dict[str, Any] = data
        self.read: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, problem: str) -> NoReturn:
        raise DatasetError(f"{self.where}: field {self.name(key)!r} {problem}: {_ADVICE}")

    def value(self, key: str) -> Any:
        if key not in self.data:
            self.fail(key, "is missing")
        self.read.add(key)
        return self.data[key]

    def _typed(self, key: str, ok: Any, want: str, nullable: bool) -> Any:
        v = self.value(key)
        if (v is None and nullable) or ok(v):
            return v
        self.fail(key, f"is {_json_type(v)}, not {want}{' or null' if nullable else ''}")

    def text(self, key: str, nullable: bool = False) -> Any:
        return self._typed(key, lambda v: isinstance(v, str), "a string", nullable)

    def integer(self, key: str) -> int:
        return self._typed(key, _is_int, "an integer", False)

    def number(self, key: str, nullable: bool = False) -> Any:
        return self._typed(key, _is_number, "a number", nullable)

    def flag(self, key: str) -> bool:
        return self._typed(key, lambda v: isinstance(v, bool), "true or false", False)

    def obj(self, key: str, nullable: bool = False) -> Any:
        return self._typed(key, lambda v: isinstance(v, dict), "a JSON object", nullable)

    def numbers(self, key: str, nulls: bool = False, integers: bool = False) -> list:
        """A list of numbers (``nulls``: a null stands for a number that was not finite)."""
        item, want = (_is_int, "an integer") if integers else (_is_number, "a number")
        v = self._typed(key, lambda v: isinstance(v, list), "a list", False)
        for i, x in enumerate(v):
            if not (item(x) or (nulls and x is None)):
                self.fail(key, f"holds {_json_type(x)} at [{i}], not {want}")
        return v

    def rest(self) -> dict[str, Any]:
        """The keys not read, in their order."""
        return {k: v for k, v in self.data.items() if k not in self.read}


_ADVICE = "the line is not a trial record this version reads; fix or remove it"


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _json_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true or false"
    if isinstance(v, int | float):
        return f"the number {v}"
    if isinstance(v, str):
        return f"the string {v[:40]!r}"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a JSON object"
    return type(v).__name__


@dataclass
class TrialStage:
    """One stage of a trial as the log keeps it: the controller's :class:`StageRecord` plus the stage
    end's errors against the true P0 (twin; None on the real cell)."""

    name: str
    ok: bool
    end_reason: str  # converged / verified / released / ... or the FailureKind that ended it
    message: str
    predictions: int
    cycles: int
    duration_s: float
    final_tcp_pose_in_base: list[float]
    final_target_in_base: list[float]
    last_t_xyz_m: Sequence[float | None]  # a prediction that was not finite reads null
    last_q_wxyz: Sequence[float | None]
    planar_error_m: float | None = None
    height_error_m: float | None = None
    yaw_error_rad: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # what the stage adds (verdict, estimate, ...)

    @classmethod
    def of(cls, stage: StageRecord, errors: dict[str, float | None]) -> TrialStage:
        return cls(
            **{key: getattr(stage, key) for key in STAGE_KEYS},
            planar_error_m=errors["planar_error_m"], height_error_m=errors["height_error_m"],
            yaw_error_rad=errors["yaw_error_rad"], extra=dict(stage.extra),
        )  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        return {
            **{key: getattr(self, key) for key in STAGE_KEYS},
            **self.extra,
            "planar_error_m": self.planar_error_m,
            "height_error_m": self.height_error_m,
            "yaw_error_rad": self.yaw_error_rad,
        }

    @classmethod
    def from_json(cls, data: Any, where: str, path: str = "stage") -> TrialStage:
        f = _Fields(data, where, path)
        stage = cls(
            name=f.text("name"),
            ok=f.flag("ok"),
            end_reason=f.text("end_reason"),
            message=f.text("message"),
            predictions=f.integer("predictions"),
            cycles=f.integer("cycles"),
            duration_s=f.number("duration_s"),
            final_tcp_pose_in_base=f.numbers("final_tcp_pose_in_base"),
            final_target_in_base=f.numbers("final_target_in_base"),
            last_t_xyz_m=f.numbers("last_t_xyz_m", nulls=True),
            last_q_wxyz=f.numbers("last_q_wxyz", nulls=True),
            planar_error_m=f.number("planar_error_m", nullable=True),
            height_error_m=f.number("height_error_m", nullable=True),
            yaw_error_rad=f.number("yaw_error_rad", nullable=True),
        )
        stage.extra = f.rest()
        return stage


@dataclass
class TrialRecord:
    """One finished trial: what it ran with, how it ended, each stage, and the timings."""

    batch_id: str
    trial_id: str  # "<batch_id>-<index:04d>"
    index: int  # 0-based within the batch
    n: int  # the batch's size
    time_utc: str
    cell_kind: str  # "sim" or "real"
    profile: dict[str, Any]  # name, hash, path
    object_name: str  # "object" in the log
    p0: dict[str, Any]  # pose_in_base, taught_at, grasp_depth_m
    models: dict[str, Any]  # coarse (null: blind), refine (null without the refinement): StageModel.info()
    fusion: bool
    refine_enabled: bool
    seed: int
    trial_seed: list[int]
    yaw_range_deg: float
    start_pose_in_base: list[float]
    start_offset_m: list[float]
    placement: dict[str, Any] | None  # the twin's placement of the object; None on the real cell
    outcome: str  # one of OUTCOMES
    failure_kind: FailureKind | None
    failure_reason: str | None
    stages: list[TrialStage]
    verdict: dict[str, Any] | None  # success, reason, verifier and its details; None without a grasp
    pregrasp_pose_in_base: list[float]
    tcp_range_m: dict[str, Any]  # lo, hi: the TCP's excursion during the trial
    servo_box_m: dict[str, Any]
    abort_batch: bool  # the arm no longer allows motion: no further trial can run
    started_utc: str
    return_ok: bool
    duration_s: float | None  # cell clock
    wall_s: float
    mode: str = "vision"  # "blind": the baseline without camera (logs before it existed: vision)
    accuracy: dict[str, Any] | None = None  # close_accuracy(); None: unknown (real cell, no close)
    format: str = TRIAL_RECORD_FORMAT
    extra: dict[str, Any] = field(default_factory=dict)  # keys this version does not know, kept

    @property
    def grasped(self) -> bool:
        """Lifted, held and centred within the finger tolerance: the verifier's success."""
        return self.outcome == "success"

    @property
    def accurate(self) -> bool | None:
        """The TCP within the tolerance of the true pre-grasp pose as the gripper closed (the twin)."""
        return None if self.accuracy is None else bool(self.accuracy["accurate"])

    def stage(self, name: str) -> TrialStage | None:
        """The first stage of that name (coarse, refine, grasp, release), None if the trial had none."""
        return next((s for s in self.stages if s.name == name), None)

    @property
    def true_p0_pose_in_base(self) -> list[float] | None:
        """P0 moved with the placed object (the twin's truth); None on the real cell."""
        return None if self.placement is None else self.placement["true_p0_pose_in_base"]

    def to_json(self) -> dict[str, Any]:
        """The log line's object (before NaN -> null): the keys in the order the log has always had."""
        return {
            "format": self.format,
            "batch_id": self.batch_id,
            "trial_id": self.trial_id,
            "index": self.index,
            "n": self.n,
            "time_utc": self.time_utc,
            "cell_kind": self.cell_kind,
            "profile": self.profile,
            "object": self.object_name,
            "p0": self.p0,
            "models": self.models,
            "fusion": self.fusion,
            "refine_enabled": self.refine_enabled,
            "seed": self.seed,
            "trial_seed": self.trial_seed,
            "yaw_range_deg": self.yaw_range_deg,
            "start_pose_in_base": self.start_pose_in_base,
            "start_offset_m": self.start_offset_m,
            "placement": self.placement,
            "outcome": self.outcome,
            "failure_kind": None if self.failure_kind is None else self.failure_kind.value,
            "failure_reason": self.failure_reason,
            "stages": [s.to_json() for s in self.stages],
            "verdict": self.verdict,
            "pregrasp_pose_in_base": self.pregrasp_pose_in_base,
            "tcp_range_m": self.tcp_range_m,
            "servo_box_m": self.servo_box_m,
            "abort_batch": self.abort_batch,
            "started_utc": self.started_utc,
            "return_ok": self.return_ok,
            "duration_s": self.duration_s,
            "wall_s": self.wall_s,
            **({"mode": self.mode, "accuracy": self.accuracy} if self.format != "c2f-trial/1" else {}),
            **self.extra,
        }

    @classmethod
    def from_json(cls, data: Any, where: str) -> TrialRecord:
        """A log line's object, checked field by field; ``where`` (file and line) heads any error."""
        f = _Fields(data, where)
        fmt = f.text("format")
        if fmt not in READABLE_FORMATS:
            f.fail("format", f"is {fmt!r}, not one of {', '.join(map(repr, READABLE_FORMATS))}")
        outcome = f.text("outcome")
        if outcome not in OUTCOMES:
            f.fail("outcome", f"is {outcome!r}, not one of {', '.join(OUTCOMES)}")
        kind = f.text("failure_kind", nullable=True)
        try:
            failure_kind = None if kind is None else FailureKind.parse(kind)
        except ValueError:
            f.fail("failure_kind", f"is {kind!r}, not a failure kind ({', '.join(FailureKind)})")
        stages = f.value("stages")
        if not isinstance(stages, list):
            f.fail("stages", f"is {_json_type(stages)}, not a list")
        record = cls(
            format=fmt,
            batch_id=f.text("batch_id"),
            trial_id=f.text("trial_id"),
            index=f.integer("index"),
            n=f.integer("n"),
            time_utc=f.text("time_utc"),
            cell_kind=f.text("cell_kind"),
            profile=f.obj("profile"),
            object_name=f.text("object"),
            p0=f.obj("p0"),
            models=_models(f),
            fusion=f.flag("fusion"),
            refine_enabled=f.flag("refine_enabled"),
            seed=f.integer("seed"),
            trial_seed=f.numbers("trial_seed", integers=True),
            yaw_range_deg=f.number("yaw_range_deg"),
            start_pose_in_base=f.numbers("start_pose_in_base"),
            start_offset_m=f.numbers("start_offset_m"),
            placement=_placement(f, where),
            outcome=outcome,
            failure_kind=failure_kind,
            failure_reason=f.text("failure_reason", nullable=True),
            stages=[TrialStage.from_json(s, where, f"stages[{i}]") for i, s in enumerate(stages)],
            verdict=f.obj("verdict", nullable=True),
            pregrasp_pose_in_base=f.numbers("pregrasp_pose_in_base"),
            tcp_range_m=f.obj("tcp_range_m"),
            servo_box_m=f.obj("servo_box_m"),
            abort_batch=f.flag("abort_batch"),
            started_utc=f.text("started_utc"),
            return_ok=f.flag("return_ok"),
            duration_s=f.number("duration_s", nullable=True),
            wall_s=f.number("wall_s"),
            mode="vision" if fmt == "c2f-trial/1" else f.text("mode"),
            accuracy=None if fmt == "c2f-trial/1" else _accuracy(f),
        )
        record.extra = f.rest()
        return record


def _models(f: _Fields) -> dict[str, Any]:
    models = _Fields(f.obj("models"), f.where, "models")
    models.obj("coarse", nullable=True)  # null: the blind baseline
    models.obj("refine", nullable=True)
    return models.data


def _accuracy(f: _Fields) -> dict[str, Any] | None:
    accuracy = f.obj("accuracy", nullable=True)
    if accuracy is not None:
        a = _Fields(accuracy, f.where, "accuracy")
        a.flag("accurate")
        a.number("position_error_mm")
        a.number("yaw_error_deg")
    return accuracy


def _placement(f: _Fields, where: str) -> dict[str, Any] | None:
    placement = f.obj("placement", nullable=True)
    if placement is not None:
        _Fields(placement, where, "placement").numbers("true_p0_pose_in_base")
    return placement
