"""Pictures of a take: Workbench renders of chosen frames and a contact sheet.

The rope renders as it is (its Geometry Nodes tube, orange where seen and red
near an invented marker); empties and armatures do not render, so for each
frame we make temporary stand-ins: a small octahedron per visible marker
empty (the character's dark blue, the raw take's grey) and a stick per bone of
each armature (blue), all in the add-on's colour scheme (palette.py) and
shown with their materials' colours. Stand-in sizes, and the rope's radius
while rendering, are set in pixels (a marker a few pixels across whatever the
take's extent). The camera is the take's own (stage.py) when asked, or an
orthographic one fitted to what is drawn over the rendered frames as seen
from its direction (a sphere around the bounding box leaves the figure
small). Everything temporary is removed and every render setting put back
afterwards, so the saved scene is unchanged. Workbench works headless (well
under a second for a 480 x 360 frame on this kind of CPU machine); EEVEE
does not.

The contact sheet is tiled with numpy from the rendered PNGs (read with
``bpy.data.images.load``) and written by :func:`write_png` (zlib, no PIL).
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from . import build_rope, palette, tags

#: stand-in kind -> palette colour key
STAND_IN_COLOURS = {"character_marker": "character_marker", "marker": "raw", "bone": "character"}
BACKGROUND = (0.96, 0.96, 0.96)
#: default preview size (pixels): six of them make a contact sheet about 1450 x 730
PREVIEW_RESOLUTION = (480, 360)
PROXY_ROLE = "render_proxy"

#: octahedron: 6 vertices, 8 triangles (a marker's stand-in)
_OCTA_VERTS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
_OCTA_FACES = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])


# --- PNG ---------------------------------------------------------------------------


def write_png(path, rgba) -> Path:
    """Write (H, W, 4) uint8 RGBA, first row at the top, as an 8-bit PNG."""
    rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ValueError(f"write_png wants (H, W, 4) RGBA, got {rgba.shape}")
    h, w = rgba.shape[:2]
    raw = np.concatenate([np.zeros((h, 1), dtype=np.uint8), rgba.reshape(h, w * 4)], axis=1)  # filter 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)) + chunk(b"IEND", b"")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
    return path


def read_image_pixels(path) -> np.ndarray:
    """(H, W, 4) float32 RGBA of an image file, first row at the top (Blender's loader)."""
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = img.size
        buf = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(buf)
    finally:
        bpy.data.images.remove(img)
    return buf.reshape(h, w, 4)[::-1].copy()  # Blender's rows run bottom-up


def contact_sheet(image_paths, out_path, columns: int | None = None, gutter: int = 4) -> Path:
    """Tile images (same size) into one PNG, row by row, `gutter` pixels apart."""
    images = [read_image_pixels(p) for p in image_paths]
    if not images:
        raise ValueError("contact_sheet needs at least one image")
    h, w = images[0].shape[:2]
    if any(im.shape[:2] != (h, w) for im in images):
        raise ValueError("contact_sheet: the images differ in size")
    n = len(images)
    columns = columns or int(math.ceil(math.sqrt(n)))
    rows = int(math.ceil(n / columns))
    sheet = np.ones((rows * h + (rows + 1) * gutter, columns * w + (columns + 1) * gutter, 4), dtype=np.float32)
    sheet[..., :3] = 1.0
    for i, im in enumerate(images):
        r, c = divmod(i, columns)
        y, x = gutter + r * (h + gutter), gutter + c * (w + gutter)
        sheet[y:y + h, x:x + w] = im
    return write_png(out_path, np.clip(np.rint(sheet * 255.0), 0, 255).astype(np.uint8))


# --- stand-ins ---------------------------------------------------------------------


#: empties drawn as markers, by role -> stand-in kind (the rope's own balls show its traces)
MARKER_KINDS = {"marker": "marker", "character_marker": "character_marker"}


def _visible_points(scene):
    """{kind: (P, 3) world positions} of the visible marker empties at the current frame.

    Once a take is tracked, its raw imported markers ("marker") are left out:
    the character set and the rope show the same points, sorted.
    """
    out: dict[str, list] = {kind: [] for kind in MARKER_KINDS.values()}
    tracked = {tags.take_of(ob) for ob in scene.objects
               if tags.role_of(ob) in ("character_marker", "rope_trace")}
    for ob in scene.objects:
        kind = MARKER_KINDS.get(tags.role_of(ob))
        if kind is None or ob.type != 'EMPTY' or ob.hide_viewport or ob.hide_render or ob.hide_get():
            continue
        if kind == "marker" and tags.take_of(ob) in tracked:
            continue
        out[kind].append(tuple(ob.matrix_world.translation))
    return {k: np.asarray(v, dtype=np.float64).reshape(-1, 3) for k, v in out.items()}


def _bone_segments(scene):
    """(B, 2, 3) world head/tail of every bone of every visible armature at the current frame."""
    segs = []
    for ob in scene.objects:
        if ob.type != 'ARMATURE' or ob.hide_render or ob.hide_get():
            continue
        mw = ob.matrix_world
        for pb in ob.pose.bones:
            segs.append((tuple(mw @ pb.head), tuple(mw @ pb.tail)))
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 3)


def _proxy_object(scene, name, verts, faces, kind):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.tolist(), [], faces.tolist())
    mesh.materials.append(palette.material(STAND_IN_COLOURS[kind]))
    ob = bpy.data.objects.new(name, mesh)
    tags.tag(ob, PROXY_ROLE)
    tags.tag(mesh, PROXY_ROLE)
    scene.collection.objects.link(ob)
    return ob


def _octahedra(points, radius):
    verts = (points[:, None, :] + radius * _OCTA_VERTS[None]).reshape(-1, 3)
    faces = (_OCTA_FACES[None] + 6 * np.arange(len(points))[:, None, None]).reshape(-1, 3)
    return verts, faces


def _sticks(segments, radius):
    """Square prisms along each segment: 8 vertices, 6 quads (as 12 triangles) each."""
    verts, faces = [], []
    for a, b in segments:
        axis = b - a
        length = np.linalg.norm(axis)
        if length < 1e-9:
            continue
        axis /= length
        helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        ring = np.array([u + v, u - v, -u - v, -u + v]) * radius
        base = len(verts)
        verts.extend(list(a + ring) + list(b + ring))
        for k in range(4):
            k1 = (k + 1) % 4
            faces.append([base + k, base + k1, base + 4 + k1])
            faces.append([base + k, base + 4 + k1, base + 4 + k])
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def make_stand_ins(scene, marker_radius=0.02, bone_radius=0.012) -> list:
    """Temporary renderable objects for the current frame (see the module docstring)."""
    made = []
    for kind, pts in _visible_points(scene).items():
        if len(pts):
            verts, faces = _octahedra(pts, marker_radius)
            made.append(_proxy_object(scene, f"_ropemocap_{kind}", verts, faces, kind))
    segs = _bone_segments(scene)
    if len(segs):
        verts, faces = _sticks(segs, bone_radius)
        if len(verts):
            made.append(_proxy_object(scene, "_ropemocap_bones", verts, faces, "bone"))
    return made


def remove_stand_ins(objects) -> None:
    for ob in objects:
        mesh = ob.data
        bpy.data.objects.remove(ob)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)


# --- camera ------------------------------------------------------------------------


def scene_points(scene, frames) -> np.ndarray:
    """(P, 3) world points of everything drawn over `frames` (markers, the rope's knots, bones)."""
    pts = []
    for frame in frames:
        scene.frame_set(int(frame))
        for arr in _visible_points(scene).values():
            pts.append(arr)
        segs = _bone_segments(scene)
        pts.append(segs.reshape(-1, 3))
        # the rope's knots (traces and ends): the tube runs through them
        pts.append(np.array([ob.matrix_world.translation[:] for ob in scene.objects
                             if tags.role_of(ob) in ("rope_trace", "rope_end") and not ob.hide_viewport]))
    pts = [p for p in pts if len(p)]
    return np.concatenate(pts) if pts else np.zeros((1, 3))


def scene_bounds(scene, frames) -> tuple[np.ndarray, float]:
    """Centre (3,) and radius (metres) of everything drawn over `frames`."""
    pts = scene_points(scene, frames)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2.0, max(float(np.linalg.norm(hi - lo)) / 2.0, 0.25)


#: the preview camera looks from front-right, a little above (Blender axes: front is -Y)
CAMERA_DIRECTION = (1.2, -1.0, 0.35)


def framing_camera(scene, frames, direction=CAMERA_DIRECTION, bounds=None, points=None, margin=0.06,
                   name="_ropemocap_camera", collection=None, role=PROXY_ROLE, take=None):
    """An orthographic camera from `direction` fitting everything drawn over `frames`.

    points: (P, 3) what must be in view (default: :func:`scene_points`);
    `bounds` (centre, radius), when given instead, is fitted as a sphere.
    `margin`: share of the picture left free on each side. The camera's
    ortho_scale (metres across the picture's wider side) is stored on it as
    ``cam.data.ortho_scale``. By default the camera is a temporary one (role
    render_proxy) in the scene's root collection; stage.py makes the take's
    own with another `name`, `collection`, `role` and `take`.
    """
    if points is None:
        if bounds is not None:
            centre, radius = bounds
            points = np.asarray(centre, dtype=np.float64) + radius * np.vstack([np.eye(3), -np.eye(3)])
        else:
            points = scene_points(scene, frames)
    points = np.asarray(points, dtype=np.float64)
    d = Vector(direction).normalized()
    rotation = (-d).to_track_quat('-Z', 'Y')
    basis = np.array(rotation.to_matrix())  # columns: picture right, picture up, towards the camera
    local = points @ basis  # (P, 3) in the camera's axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    width, height = max(hi[0] - lo[0], 0.1), max(hi[1] - lo[1], 0.1)
    rx, ry = scene.render.resolution_x, scene.render.resolution_y
    # ortho_scale spans the wider side of the picture (sensor fit AUTO)
    across = max(width * rx / ry, height) if ry > rx else max(width, height * rx / ry)
    cam_data = bpy.data.cameras.new(name)
    cam_data.type = 'ORTHO'
    cam_data.ortho_scale = across / (1.0 - 2.0 * margin)
    cam = bpy.data.objects.new(name, cam_data)
    tags.tag(cam, role, take)
    tags.tag(cam_data, role, take)
    (collection or scene.collection).objects.link(cam)
    depth = hi[2] - lo[2]
    at = np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, hi[2] + 1.0])  # in front of everything
    cam.location = Vector(basis @ at)
    cam.rotation_euler = rotation.to_euler()
    cam_data.clip_start = 0.01
    cam_data.clip_end = depth + 2.0
    return cam


# --- render ------------------------------------------------------------------------


def _remember(scene):
    r = scene.render
    return {"engine": r.engine, "x": r.resolution_x, "y": r.resolution_y, "pct": r.resolution_percentage,
            "path": r.filepath, "fmt": r.image_settings.file_format, "camera": scene.camera,
            "frame": scene.frame_current, "color_type": scene.display.shading.color_type,
            "light": scene.display.shading.light, "world": scene.world,
            "view": scene.view_settings.view_transform}


def _restore(scene, saved):
    r = scene.render
    r.engine, r.resolution_x, r.resolution_y = saved["engine"], saved["x"], saved["y"]
    r.resolution_percentage, r.filepath = saved["pct"], saved["path"]
    r.image_settings.file_format = saved["fmt"]
    scene.camera = saved["camera"]
    scene.display.shading.color_type = saved["color_type"]
    scene.display.shading.light = saved["light"]
    scene.world = saved["world"]
    scene.view_settings.view_transform = saved["view"]
    scene.frame_set(saved["frame"])


def _thicken_ropes(scene, radius):
    """Give every rope tube a radius of at least `radius` while rendering (a 5 mm rope is under a
    pixel in a 320 x 240 picture of a whole take); returns what to put back."""
    changed = []
    for ob in scene.objects:
        mod = ob.modifiers.get(build_rope.MODIFIER) if tags.role_of(ob) == "rope_curve" else None
        if mod is None or mod.node_group is None:
            continue
        key = build_rope.rope_nodes.input_identifier(mod.node_group, "Radius")
        changed.append((ob, key, float(mod[key])))
        mod[key] = max(float(mod[key]), radius)
        ob.update_tag()
    return changed


def render_frames(context, frames, out_dir, *, resolution=PREVIEW_RESOLUTION, prefix="frame",
                  use_scene_camera: bool = False) -> list[Path]:
    """Render `frames` (scene frames) with Workbench to ``out_dir/<prefix>_<frame>.png``.

    A temporary camera frames everything drawn over these frames, unless
    `use_scene_camera` and the scene has one (then its orthographic scale,
    or the bounds of what is drawn, sets the stand-ins' size). Returns the PNG paths.
    """
    scene = context.scene
    frames = [int(f) for f in frames]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    saved = _remember(scene)
    made_camera = None
    world = None
    thickened = []
    paths = []
    try:
        r = scene.render
        r.engine = 'BLENDER_WORKBENCH'
        r.resolution_x, r.resolution_y = int(resolution[0]), int(resolution[1])
        r.resolution_percentage = 100
        r.image_settings.file_format = 'PNG'
        scene.display.shading.light = 'STUDIO'
        scene.display.shading.color_type = 'MATERIAL'  # the palette's materials: the viewport's colours
        scene.view_settings.view_transform = 'Standard'  # colours as given, not tone-mapped
        world = bpy.data.worlds.new("_ropemocap_world")
        world.color = BACKGROUND
        scene.world = world
        points = scene_points(scene, frames)
        if not (use_scene_camera and scene.camera is not None):
            made_camera = framing_camera(scene, frames, points=points)
            scene.camera = made_camera
            # metres per pixel: stand-ins a few pixels wide whatever the take's extent
            size = made_camera.data.ortho_scale / max(r.resolution_x, r.resolution_y)
        elif scene.camera.data.type == 'ORTHO':
            size = scene.camera.data.ortho_scale / max(r.resolution_x, r.resolution_y)
        else:
            _centre, radius = scene_bounds(scene, frames)
            size = 2.2 * radius / min(r.resolution_x, r.resolution_y)
        thickened = _thicken_ropes(scene, radius=1.3 * size)
        for frame in frames:
            scene.frame_set(frame)
            stand_ins = make_stand_ins(scene, marker_radius=3.4 * size, bone_radius=1.3 * size)
            try:
                path = out_dir / f"{prefix}_{frame:05d}.png"
                r.filepath = str(path)
                bpy.ops.render.render(write_still=True)
                paths.append(path)
            finally:
                remove_stand_ins(stand_ins)
    finally:
        for ob, key, radius in thickened:
            ob.modifiers[build_rope.MODIFIER][key] = radius
            ob.update_tag()
        _restore(scene, saved)
        if made_camera is not None:
            cam_data = made_camera.data
            bpy.data.objects.remove(made_camera)
            bpy.data.cameras.remove(cam_data)
        if world is not None:
            bpy.data.worlds.remove(world)
    return paths


def pick_frames(first: int, last: int, count: int = 6) -> list[int]:
    """`count` scene frames spread evenly over [first, last] (ends included)."""
    if last <= first or count <= 1:
        return [int(first)]
    return sorted({int(round(f)) for f in np.linspace(first, last, count)})


def preview(context, out_dir, frames=None, *, resolution=PREVIEW_RESOLUTION, prefix="frame", columns=None):
    """Render frames (default: 6 spread over the scene range) and their contact sheet.

    Returns (frame PNG paths, contact sheet path ``out_dir/<prefix>_sheet.png``).
    """
    scene = context.scene
    frames = frames or pick_frames(scene.frame_start, scene.frame_end)
    paths = render_frames(context, frames, out_dir, resolution=resolution, prefix=prefix)
    sheet = contact_sheet(paths, Path(out_dir) / f"{prefix}_sheet.png", columns=columns)
    return paths, sheet
