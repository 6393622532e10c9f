"""The graspable objects of the twin: geometry, mass and code-generated textures.

Each object's body frame sits at the centre of its bounding box, so ``object_pose_in_base`` is the
point a centred grasp aims at. Extents are full sizes in metres in the object's own frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.sim import textures as tx

# Object contact: friction (slide, torsion, roll) and torsional friction (condim 4) so a held object
# does not spin about the finger axis.
OBJECT_CONTACT = 'contype="1" conaffinity="1" condim="4" friction="1.0 0.01 0.0001"'


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    size_m: tuple[float, float, float]  # full extents x, y, z in the object frame
    mass_kg: float
    textures: tuple[tx.TextureSpec, ...]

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
        (tx.TextureSpec("cube_tex", "cube", 64, tx.noisy_flat((0.035, 0.035, 0.04), 0.2)),),
    ),
    "cylinder": ObjectSpec(
        "cylinder",
        (0.045, 0.045, 0.06),
        0.07,
        (tx.TextureSpec("cylinder_tex", "cube", 64, tx.stripes((0.95, 0.45, 0.05), (0.95, 0.9, 0.8), 6)),),
    ),
    "prism": ObjectSpec(
        "prism",
        (float(_PRISM_VERTEX_DIAMETER_M), _PRISM_FLATS_M, 0.05),
        0.07,
        (tx.TextureSpec("prism_tex", "2d", 128, tx.checker((0.95, 0.85, 0.1), (0.15, 0.1, 0.05), 6)),),
    ),
    "bottle": ObjectSpec(
        "bottle",
        (0.048, 0.048, 0.09),
        0.09,
        (tx.TextureSpec("bottle_tex", "cube", 64, tx.label_band((0.8, 0.1, 0.1), (0.95, 0.95, 0.9))),),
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
