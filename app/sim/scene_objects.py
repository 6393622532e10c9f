"""The graspable objects of the twin: geometry, mass and code-generated textures.

Each object's body frame sits at the centre of its bounding box, so ``object_pose_in_base`` is the
point a centred grasp aims at. Extents are full sizes in metres in the object's own frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.sim import textures as tx

Painter = Callable[[tuple[float, ...]], tx.TextureFn]  # body colour -> the object's texture maker

# Object contact: friction (slide, torsion, roll) and torsional friction (condim 4) so a held object
# does not spin about the finger axis.
OBJECT_CONTACT = 'contype="1" conaffinity="1" condim="4" friction="1.0 0.01 0.0001"'
TABLE_HALF_M = 1.2  # the table top spans +- this in x and y about the base


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    size_m: tuple[float, float, float]  # full extents x, y, z in the object frame
    mass_kg: float
    texture_kind: str  # "cube" or "2d"
    texture_px: int
    body_rgb: tuple[float, float, float]  # the object's own colour (what ``paint`` gets by default)
    paint: Painter
    # the smallest turn about the vertical after which the parallel gripper (itself symmetric under a
    # half turn) holds the object the same way: the cube 90 deg, the hexagonal prism 60 deg, round
    # objects 0 (any turn)
    grasp_yaw_symmetry_deg: float = 360.0
    # the turn after which both the wrist image and the grasp repeat: what a yaw head may learn modulo
    # ([train] yaw_symmetry_deg; the demo's --yaw sets it from here). The cube 90 deg; 360 (none) where
    # no turn inside a +-45 deg range repeats both: the prism's hexagon grasps alike every 60 deg but its
    # checkered top repeats only every half turn, and folding its labels at 60 deg measured 70 % grasped,
    # 16 % accurate (bench/RESULTS.md)
    label_yaw_symmetry_deg: float = 360.0

    @property
    def texture_name(self) -> str:
        return f"{self.name}_tex"

    def texture(self, rgb: tuple[float, ...] | None = None, label: bool = False) -> tx.TextureSpec:
        """The object's texture in body colour ``rgb`` (None: its own), with a printed label or not."""
        make = self.paint(self.body_rgb if rgb is None else tuple(rgb))
        if label:
            make = tx.labelled(make, self.texture_kind)
        return tx.TextureSpec(self.texture_name, self.texture_kind, self.texture_px, make)

    @property
    def textures(self) -> tuple[tx.TextureSpec, ...]:
        return (self.texture(),)

    def scaled(self, factor: float) -> ObjectSpec:
        """The same object ``factor`` times larger in every direction, its mass with its volume."""
        if factor == 1.0:
            return self
        x, y, z = (float(s * factor) for s in self.size_m)
        return dataclasses.replace(self, size_m=(x, y, z), mass_kg=float(self.mass_kg * factor**3))

    @property
    def rest_height_m(self) -> float:
        """Height of the object centre above the table when it stands upright."""
        return self.size_m[2] / 2.0

    def assets_mjcf(self) -> str:
        parts = [t.mjcf() for t in self.textures]
        parts += [f'<material name="{t.name}" texture="{t.name}"/>' for t in self.textures]
        if self.name == "prism":
            parts.append(_hex_prism_mesh(self.size_m))
        return "\n".join(parts)

    def geoms_mjcf(self) -> str:
        return _GEOMS[self.name](self)


def _cube_geoms(spec: ObjectSpec) -> str:
    hx, hy, hz = (s / 2 for s in spec.size_m)
    return (
        f'<geom name="{spec.name}_geom" type="box" size="{hx} {hy} {hz}" mass="{spec.mass_kg}" '
        f'material="{spec.name}_tex" {OBJECT_CONTACT}/>'
    )


def _cylinder_geoms(spec: ObjectSpec) -> str:
    radius, half_h = spec.size_m[0] / 2, spec.size_m[2] / 2
    return (
        f'<geom name="{spec.name}_geom" type="cylinder" size="{radius} {half_h}" '
        f'mass="{spec.mass_kg}" material="{spec.name}_tex" {OBJECT_CONTACT}/>'
    )


def _prism_geoms(spec: ObjectSpec) -> str:
    return (
        f'<geom name="{spec.name}_geom" type="mesh" mesh="{spec.name}_mesh" mass="{spec.mass_kg}" '
        f'material="{spec.name}_tex" {OBJECT_CONTACT}/>'
    )


# Bottle proportions as fractions of the total height: body, neck, cap.
_BOTTLE_BODY, _BOTTLE_NECK, _BOTTLE_CAP = 0.70, 0.20, 0.10


def _bottle_geoms(spec: ObjectSpec) -> str:
    radius, height = spec.size_m[0] / 2, spec.size_m[2]
    bottom = -height / 2
    body_h, neck_h, cap_h = (f * height for f in (_BOTTLE_BODY, _BOTTLE_NECK, _BOTTLE_CAP))
    body_z = bottom + body_h / 2
    neck_z = bottom + body_h + neck_h / 2
    cap_z = bottom + body_h + neck_h + cap_h / 2
    m = spec.mass_kg
    return "\n".join(
        [
            f'<geom name="{spec.name}_geom" type="cylinder" size="{radius} {body_h / 2}" pos="0 0 {body_z}" '
            f'mass="{0.85 * m}" material="{spec.name}_tex" {OBJECT_CONTACT}/>',
            f'<geom name="{spec.name}_neck" type="cylinder" size="{0.45 * radius} {neck_h / 2}" '
            f'pos="0 0 {neck_z}" mass="{0.1 * m}" rgba="0.85 0.85 0.9 1" {OBJECT_CONTACT}/>',
            f'<geom name="{spec.name}_cap" type="cylinder" size="{0.55 * radius} {cap_h / 2}" '
            f'pos="0 0 {cap_z}" mass="{0.05 * m}" rgba="0.05 0.3 0.05 1" {OBJECT_CONTACT}/>',
        ]
    )


def _hex_prism_mesh(size_m: tuple[float, float, float]) -> str:
    """A hexagonal prism with flats facing +-y (so a yaw-0 grasp across y closes on two flats).

    Every face gets its own vertices so the shading is flat and each side carries its own texture strip.
    """
    circum = size_m[0] / 2  # vertex radius; the extent along x is vertex to vertex
    half_h = size_m[2] / 2
    angles = np.arange(7) * np.pi / 3
    ring = np.stack([circum * np.cos(angles), circum * np.sin(angles)], axis=1)
    verts: list[tuple[float, float, float]] = []
    uvs: list[tuple[float, float]] = []
    faces: list[tuple[int, int, int]] = []
    for k in range(6):
        base = len(verts)
        for (x, y), u in ((ring[k], k / 6), (ring[k + 1], (k + 1) / 6)):
            verts += [(x, y, -half_h), (x, y, half_h)]
            uvs += [(u, 1.0), (u, 0.0)]
        faces += [(base, base + 2, base + 3), (base, base + 3, base + 1)]
    for z, sign in ((half_h, 1), (-half_h, -1)):
        centre = len(verts)
        verts.append((0.0, 0.0, z))
        uvs.append((0.5, 0.5))
        for k in range(6):
            verts.append((ring[k][0], ring[k][1], z))
            uvs.append((0.5 + 0.5 * np.cos(angles[k]), 0.5 + 0.5 * np.sin(angles[k])))
        for k in range(6):
            a, b = centre + 1 + k, centre + 1 + (k + 1) % 6
            faces.append((centre, a, b) if sign > 0 else (centre, b, a))

    def flat(rows) -> str:
        return " ".join(f"{v:.6g}" for row in rows for v in row)

    return (
        f'<mesh name="prism_mesh" vertex="{flat(verts)}" texcoord="{flat(uvs)}" '
        f'face="{" ".join(str(i) for f in faces for i in f)}"/>'
    )


_GEOMS = {
    "cube": _cube_geoms,
    "cylinder": _cylinder_geoms,
    "prism": _prism_geoms,
    "bottle": _bottle_geoms,
}

# Across-flats width of the hexagonal prism (what the fingers meet at yaw 0) and its vertex diameter.
_PRISM_FLATS_M = 0.045
_PRISM_VERTEX_DIAMETER_M = _PRISM_FLATS_M / np.cos(np.pi / 6)

OBJECTS: dict[str, ObjectSpec] = {
    "cube": ObjectSpec(
        "cube",
        (0.05, 0.05, 0.05),
        0.08,
        "cube",
        64,
        (0.035, 0.035, 0.04),
        lambda rgb: tx.noisy_flat(rgb, 0.2),
        grasp_yaw_symmetry_deg=90.0,
        label_yaw_symmetry_deg=90.0,
    ),
    "cylinder": ObjectSpec(
        "cylinder",
        (0.045, 0.045, 0.06),
        0.07,
        "cube",
        64,
        (0.95, 0.45, 0.05),
        lambda rgb: tx.stripes(rgb, (0.95, 0.9, 0.8), 6),
        grasp_yaw_symmetry_deg=0.0,
    ),
    "prism": ObjectSpec(
        "prism",
        (float(_PRISM_VERTEX_DIAMETER_M), _PRISM_FLATS_M, 0.05),
        0.07,
        "2d",
        128,
        (0.95, 0.85, 0.1),
        lambda rgb: tx.checker(rgb, (0.15, 0.1, 0.05), 6),
        grasp_yaw_symmetry_deg=60.0,
    ),
    "bottle": ObjectSpec(
        "bottle",
        (0.048, 0.048, 0.09),
        0.09,
        "cube",
        64,
        (0.8, 0.1, 0.1),
        lambda rgb: tx.label_band(rgb, (0.95, 0.95, 0.9)),
        grasp_yaw_symmetry_deg=0.0,
    ),
}

OBJECT_NAMES: tuple[str, ...] = tuple(OBJECTS)


def object_spec(name: str) -> ObjectSpec:
    from app.errors import ConfigError

    if name not in OBJECTS:
        raise ConfigError(
            f"scene.object = {name!r} is not a twin object: choose one of {', '.join(OBJECT_NAMES)}"
        )
    return OBJECTS[name]


# --- clutter: other things on the table, outside the grasp zone ----------------------------------

CLUTTER_SLOTS = 8  # bodies pre-allocated in every model: a drawn scene shows 0..8 without recompiling
CLUTTER_SHAPES = ("box", "cylinder", "sphere")
CLUTTER_PARK_M = (0.0, 0.0, -0.5)  # an unused slot waits under the table top, inside the model's bounds


@dataclass(frozen=True)
class ClutterItem:
    """One thing on the table: a static box, upright cylinder or sphere resting on the top."""

    shape: str  # one of CLUTTER_SHAPES
    size_m: tuple[float, float, float]  # full extents x, y, z (cylinder: x = y = diameter; sphere: all)
    rgb: tuple[float, float, float]
    xy_m: tuple[float, float]
    yaw_rad: float

    @property
    def footprint_radius_m(self) -> float:
        """Radius of the circle on the table that holds the item at any yaw."""
        if self.shape == "box":
            return float(np.hypot(self.size_m[0], self.size_m[1]) / 2)
        return self.size_m[0] / 2

    @property
    def mj_size(self) -> tuple[float, float, float]:
        """MuJoCo's ``size`` of the geom (half sizes; cylinder radius and half height; sphere radius)."""
        x, y, z = self.size_m
        if self.shape == "box":
            return (x / 2, y / 2, z / 2)
        if self.shape == "cylinder":
            return (x / 2, z / 2, 0.0)
        return (x / 2, 0.0, 0.0)

    @property
    def half_extents_m(self) -> tuple[float, float, float]:
        """The geom's bounding box half sizes in its own frame (MuJoCo's ``geom_aabb`` size part)."""
        x, y, z = self.size_m
        return (x / 2, y / 2, z / 2)

    @property
    def bound_radius_m(self) -> float:
        """Radius of the sphere about the geom's centre that holds it (MuJoCo's ``geom_rbound``)."""
        x, y, z = (s / 2 for s in self.size_m)
        if self.shape == "box":
            return float(np.sqrt(x * x + y * y + z * z))
        return float(np.hypot(x, z)) if self.shape == "cylinder" else x

    @property
    def rest_pos_m(self) -> tuple[float, float, float]:
        return (self.xy_m[0], self.xy_m[1], self.size_m[2] / 2)


def clutter_slot_name(i: int) -> str:
    return f"clutter{i}"


def clutter_mjcf(items: tuple[ClutterItem, ...]) -> str:
    """The clutter slots: ``items`` on the table, the remaining slots parked, transparent and without
    contacts (a transparent geom is not drawn, so they cost no render time and change no image)."""
    parts = []
    for i in range(CLUTTER_SLOTS):
        name = clutter_slot_name(i)
        if i < len(items):
            it = items[i]
            quat = (np.cos(it.yaw_rad / 2), 0.0, 0.0, np.sin(it.yaw_rad / 2))
            size = " ".join(f"{v:.6g}" for v in it.mj_size if v > 0)
            rgba = " ".join(f"{c:.4g}" for c in (*it.rgb, 1.0))
            pos = " ".join(f"{v:.6g}" for v in it.rest_pos_m)
            quat_s = " ".join(f"{v:.9g}" for v in quat)
            geom = f'type="{it.shape}" size="{size}" rgba="{rgba}" contype="1" conaffinity="1"'
        else:
            pos, quat_s = " ".join(str(v) for v in CLUTTER_PARK_M), "1 0 0 0"
            geom = 'type="box" size="0.01 0.01 0.01" rgba="0.5 0.5 0.5 0" contype="0" conaffinity="0"'
        parts.append(f'<body name="{name}" pos="{pos}" quat="{quat_s}"><geom name="{name}" {geom}/></body>')
    return "\n".join(parts)
