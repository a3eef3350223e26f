"""World spec -> MuJoCo MJCF (XML text + an in-memory asset table of PNG textures).

The scene is static: every solid is a world-body geom with collisions disabled (the robot's
motion is kinematic, see :mod:`drivers.sim.robot`); the only moving thing is the camera,
which the renderer places directly. Shadows and multisampling are off (MEASURED.md: a 512²
shadow map costs 3×, MSAA ×4 about 2×) and lighting comes from a few point lights plus
ambient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from drivers.sim.geometry import Solid, build_solids
from drivers.sim.spec import BUILTIN_TEXTURES, MaterialSpec, WorldSpec

__all__ = ["BOOK_COLOURS", "CAMERA_NAME", "Scene", "build_scene"]

CAMERA_NAME = "robot"
BOOK_COLOURS = [(0.7, 0.1, 0.1), (0.1, 0.3, 0.6), (0.1, 0.5, 0.2), (0.8, 0.7, 0.2),
                (0.4, 0.2, 0.5), (0.9, 0.9, 0.85), (0.2, 0.2, 0.2), (0.8, 0.4, 0.1)]


@dataclass(frozen=True)
class Scene:
    xml: str
    assets: dict[str, bytes]
    solids: tuple[Solid, ...]


def _f(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _texture_xml(material: MaterialSpec, assets: dict[str, bytes]) -> list[str]:
    from drivers.sim.textures import pattern_image, png_bytes

    name = quoteattr(material.name)
    shine = f'specular="{material.specular:.3g}" shininess="0.2" reflectance="0"'
    if material.texture == "flat":
        return [f'<material name={name} rgba="{_f(*material.rgb1)} 1" {shine}/>']
    if material.texture in BUILTIN_TEXTURES:
        return [f'<texture name={name} type="2d" builtin="{material.texture}" width="128" height="128" '
                f'rgb1="{_f(*material.rgb1)}" rgb2="{_f(*material.rgb2)}"/>']
    file_name = f"{material.name}.png"
    assets[file_name] = png_bytes(pattern_image(material))
    return [f'<texture name={name} type="2d" file={quoteattr(file_name)}/>']


def _texrepeat(solid: Solid, repeat_m: float) -> tuple[float, float]:
    """Repetitions across a face so one texture period spans ``repeat_m``.

    MuJoCo's ``texuniform`` scales box faces by the wrong extents for thin boxes, so each solid
    gets its own repeat: flat solids (floors, rugs, table tops) by their top face, upright ones
    by their widest side face."""
    sx, sy, sz = 2 * solid.half_xy[0], 2 * solid.half_xy[1], solid.z1_m - solid.z0_m
    if solid.shape == "cylinder":
        return (math.pi * sx / repeat_m, sz / repeat_m)
    if sz < 0.2 * min(sx, sy):
        return (sx / repeat_m, sy / repeat_m)
    return (max(sx, sy) / repeat_m, sz / repeat_m)


def _solid_materials(spec: WorldSpec, solids: list[Solid]) -> tuple[list[str], list[str]]:
    """One material per (textured material, repeat) pair; returns the XML lines and, per solid,
    the material name its geom uses."""
    lines: list[str] = []
    made: dict[tuple[str, float, float], str] = {}
    names = []
    for solid in solids:
        material = spec.materials.get(solid.material)
        if material is None or material.texture == "flat":
            names.append(solid.material)
            continue
        rx, ry = (round(v, 2) for v in _texrepeat(solid, material.repeat_m))
        key = (material.name, rx, ry)
        if key not in made:
            made[key] = f"{material.name}@{len(made)}"
            lines.append(f'<material name={quoteattr(made[key])} texture={quoteattr(material.name)} '
                         f'texrepeat="{_f(max(rx, 0.01), max(ry, 0.01))}" texuniform="false" '
                         f'specular="{material.specular:.3g}" shininess="0.2" reflectance="0"/>')
        names.append(made[key])
    return lines, names


def _assets(spec: WorldSpec, assets: dict[str, bytes]) -> list[str]:
    from drivers.sim.textures import png_bytes, poster_image

    lines: list[str] = []
    for material in spec.materials.values():
        lines += _texture_xml(material, assets)
    for i, rgb in enumerate(BOOK_COLOURS):
        lines.append(f'<material name="book{i}" rgba="{_f(*rgb)} 1" specular="0.2"/>')
    for poster in spec.posters:
        name = f"poster:{poster.name}"
        assets[f"{name}.png"] = png_bytes(poster_image(poster))
        lines.append(f'<texture name={quoteattr(name)} type="2d" file={quoteattr(name + ".png")}/>')
        lines.append(f'<material name={quoteattr(name)} texture={quoteattr(name)} texrepeat="1 1" '
                     'specular="0.05"/>')
    return lines


def _geom_xml(solid: Solid, material_name: str) -> str:
    name = quoteattr(solid.name)
    material = quoteattr(material_name)
    zc = (solid.z0_m + solid.z1_m) / 2
    hz = (solid.z1_m - solid.z0_m) / 2
    common = f'name={name} material={material} contype="0" conaffinity="0" group="0"'
    if solid.shape == "cylinder":
        return (f'<geom type="cylinder" {common} pos="{_f(*solid.center_xy, zc)}" '
                f'size="{_f(solid.half_xy[0], hz)}"/>')
    half_yaw = solid.yaw_rad / 2
    quat = _f(math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw))
    return (f'<geom type="box" {common} pos="{_f(*solid.center_xy, zc)}" quat="{quat}" '
            f'size="{_f(*solid.half_xy, hz)}"/>')


def build_scene(spec: WorldSpec, *, max_width: int = 1024, max_height: int = 1024) -> Scene:
    """The MJCF for a world, with an offscreen buffer of at least ``max_width × max_height``."""
    solids = build_solids(spec)
    assets: dict[str, bytes] = {}
    material_lines, geom_materials = _solid_materials(spec, solids)
    x0, y0, x1, y1 = spec.bounds()
    extent = max(x1 - x0, y1 - y0, spec.wall_height_m)
    # znear/zfar are fractions of the extent; keep the near plane at about 2 cm
    znear = 0.02 / extent
    amb = spec.ambient
    lights = [f'<light pos="{_f(*light.pos)}" dir="0 0 -1" directional="false" cutoff="180" exponent="0" '
              f'diffuse="{_f(*light.diffuse)}" specular="0.05 0.05 0.05" castshadow="false" '
              'attenuation="1 0 0"/>' for light in spec.lights]
    lines = [
        f"<mujoco model={quoteattr(spec.name)}>",
        '  <compiler angle="radian"/>',
        f'  <statistic extent="{extent:.4g}" center="{_f((x0 + x1) / 2, (y0 + y1) / 2, 1.0)}"/>',
        "  <visual>",
        f'    <global offwidth="{max_width}" offheight="{max_height}" fovy="{spec.camera.fovy_deg:.4g}"/>',
        # one quad per box face (default 4x4) halves the CPU cost per frame on llvmpipe;
        # lighting is per vertex, so big faces shade a little flatter
        '    <quality shadowsize="0" offsamples="0" numquads="1" numslices="16" numstacks="2"/>',
        f'    <headlight active="1" ambient="{_f(amb, amb, amb)}" diffuse="0 0 0" specular="0 0 0"/>',
        f'    <map znear="{znear:.4g}" zfar="{4.0:.4g}"/>',
        "  </visual>",
        "  <asset>",
        *("    " + line for line in _assets(spec, assets)),
        *("    " + line for line in material_lines),
        "  </asset>",
        "  <worldbody>",
        *("    " + line for line in lights),
        *("    " + _geom_xml(s, m) for s, m in zip(solids, geom_materials, strict=True)),
        f'    <camera name="{CAMERA_NAME}" pos="0 0 {spec.camera.height_m:.4g}" '
        f'fovy="{spec.camera.fovy_deg:.4g}" xyaxes="0 -1 0 0 0 1"/>',
        "  </worldbody>",
        "</mujoco>",
    ]
    return Scene(xml="\n".join(lines) + "\n", assets=assets, solids=tuple(solids))
