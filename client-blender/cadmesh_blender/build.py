"""A cadmesh scene as Blender data: empties for assemblies, one object per occurrence, one
mesh datablock per prototype shared by its occurrences, Principled BSDF materials with the CAD
colours (per face where the CAD has face colours), UV and lightmap layers, custom split
normals, true size in metres, Z up (as the CAD file and Blender both have it)."""

import bpy
import numpy as np
from mathutils import Matrix

SCENE_PROP = "cadmesh_scene"
PART_PROP = "cadmesh_part"
REVISION_PROP = "cadmesh_revision"
CHART_ATTR = "cadmesh_chart"
EXACT_NORMALS_PROP = "cadmesh_exact_normals"


def _linear(c: float) -> float:
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def material(scene_pb, index: int):
    """The Blender material for scene material `index` (made once per name and colour)."""
    m = scene_pb.materials[index]
    rgba = list(m.srgba) + [1.0] * (4 - len(m.srgba))
    name = m.name or f"cadmesh {index}"
    key = f"{name} {rgba[0]:.3f} {rgba[1]:.3f} {rgba[2]:.3f} {rgba[3]:.3f}"
    mat = bpy.data.materials.get(key)
    if mat is None:
        mat = bpy.data.materials.new(key)
        mat.use_nodes = True
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        color = (_linear(rgba[0]), _linear(rgba[1]), _linear(rgba[2]), rgba[3])
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = color
            bsdf.inputs["Alpha"].default_value = rgba[3]
        mat.diffuse_color = color
        if rgba[3] < 1.0:
            mat.blend_method = "BLEND"
    return mat


# Where Blender's own smooth normals (the angle-weighted average of a vertex's triangles) are
# within this of the exact ones at every vertex, the mesh keeps them: setting custom split
# normals costs Blender two passes over every corner (1.3 s on a 1.2M-triangle part, more than
# the rest of the mesh together), and half a degree does not show in shading. Elsewhere (coarse
# meshes, slivers) the exact normals are set.
SAME_NORMAL_DEGREES = 0.5


def fill_mesh(me, data, part_pb, scene_pb, unit: float, exact_normals: bool | None = None):
    """Puts `data` (payload.MeshData) into mesh `me`, replacing what it had; material slots:
    the part's colour first, then each face colour. `exact_normals` (None: as the mesh was
    imported) sets custom split normals where Blender's own differ from the exact ones."""
    if exact_normals is None:
        exact_normals = bool(me.get(EXACT_NORMALS_PROP, True))
    me.clear_geometry()
    v, t = len(data.positions), len(data.indices)
    me.vertices.add(v)
    me.vertices.foreach_set("co", (data.positions * unit).astype(np.float32).ravel())
    # Blender copies a buffer whole only when its type is the property's own: the corner's
    # vertex and the polygon's loop start and count are unsigned, and a signed buffer would be
    # converted item by item (15 times slower: 0.5 s on a 1.2M-triangle part).
    me.loops.add(t * 3)
    me.loops.foreach_set("vertex_index", data.indices.astype(np.uint32, copy=False).ravel())
    me.polygons.add(t)
    me.polygons.foreach_set("loop_start", np.arange(0, t * 3, 3, dtype=np.uint32))
    me.polygons.foreach_set("loop_total", np.full(t, 3, dtype=np.uint32))
    me.polygons.foreach_set("use_smooth", np.ones(t, dtype=bool))

    # Materials: slot 0 the part's own (or none), then the face colours it uses.
    me.materials.clear()
    slots = {}
    base = part_pb.material
    me.materials.append(material(scene_pb, base) if base >= 0 else None)
    face_slot = np.zeros(
        max(int(part_pb.faces), int(data.faces.max(initial=0)) + 1), dtype=np.int32
    )
    for f, m in enumerate(part_pb.face_materials):
        if m >= 0 and m != base and f < len(face_slot):
            if m not in slots:
                slots[m] = len(me.materials)
                me.materials.append(material(scene_pb, m))
            face_slot[f] = slots[m]
    if slots:
        # Blender 3.4 keeps the slots as the "material_index" attribute, which takes a buffer
        # whole; the polygons' own property converts item by item.
        attr = me.attributes.get("material_index") or me.attributes.new(
            "material_index", "INT", "FACE"
        )
        attr.data.foreach_set("value", face_slot[data.faces.astype(np.int64)])

    corners = data.indices.astype(np.int64).ravel()
    for name, uv in (("UVMap", data.uvs), ("Lightmap", data.lightmap)):
        if uv is not None:
            layer = me.uv_layers.new(name=name)
            layer.data.foreach_set("uv", uv[corners].astype(np.float32).ravel())
    if data.charts is not None:
        # Each polygon's UV chart, so that faces selected in Edit Mode name their charts.
        attr = me.attributes.get(CHART_ATTR) or me.attributes.new(CHART_ATTR, "INT", "FACE")
        attr.data.foreach_set("value", data.charts.astype(np.int32))
    me.update()
    normals = data.normals.astype(np.float32)
    me.use_auto_smooth = exact_normals and not _own_normals_suffice(me, normals)
    if me.use_auto_smooth:
        me.normals_split_custom_set_from_vertices(normals)
    me[EXACT_NORMALS_PROP] = exact_normals
    me[PART_PROP] = part_pb.part_id
    me[REVISION_PROP] = part_pb.revision


def _own_normals_suffice(me, normals: np.ndarray) -> bool:
    """Whether Blender's smooth vertex normals of `me` are within SAME_NORMAL_DEGREES of
    `normals` (the exact ones, unit length) at every vertex."""
    if not len(normals):
        return True
    own = np.empty(len(normals) * 3, dtype=np.float32)
    me.vertex_normals.foreach_get("vector", own)
    cosines = np.einsum("ij,ij->i", own.reshape(-1, 3), normals)
    return bool(cosines.min() >= np.cos(np.radians(SAME_NORMAL_DEGREES)))


def _matrix(node_pb, unit: float) -> Matrix:
    t = list(node_pb.transform)
    if len(t) != 12:
        return Matrix.Identity(4)
    return Matrix(
        (
            (t[0], t[1], t[2], t[3] * unit),
            (t[4], t[5], t[6], t[7] * unit),
            (t[8], t[9], t[10], t[11] * unit),
            (0.0, 0.0, 0.0, 1.0),
        )
    )


def _set_metadata(obj, entries):
    """The CAD metadata (product id, attributes, layers, validation properties) as the
    object's custom properties, which the Object properties show and exporters keep. Blender's
    property names stop at 63 characters; cadmesh's own names are not overwritten."""
    for m in entries:
        if m.key and len(m.key) <= 63 and not m.key.startswith("cadmesh_"):
            obj[m.key] = m.value


def build_scene(scene_pb, meshes: dict, collection):
    """Objects for every node of `scene_pb` in `collection`; `meshes` maps part id to its
    Blender mesh. Returns the root objects."""
    unit = scene_pb.unit_to_meter or 0.001
    parts = {p.part_id: p for p in scene_pb.parts}
    made, roots = [], []
    for i, n in enumerate(scene_pb.nodes):
        name = n.name or n.product_name or f"node {i}"
        data = meshes.get(n.part_id) if n.part_id else None
        obj = bpy.data.objects.new(name, data)
        if data is None:
            obj.empty_display_type = "PLAIN_AXES"
            obj.empty_display_size = 0.01
        obj[SCENE_PROP] = scene_pb.scene_id
        if n.part_id:
            obj[PART_PROP] = n.part_id
            part = parts.get(n.part_id)
            if part is not None:
                _set_metadata(obj, part.metadata)
            # An occurrence coloured where its part is not: the colour on the object's slot.
            if part is not None and part.material < 0 and n.material >= 0 and data is not None:
                obj.material_slots[0].link = "OBJECT"
                obj.material_slots[0].material = material(scene_pb, n.material)
        else:
            _set_metadata(obj, n.metadata)
        collection.objects.link(obj)
        if n.parent >= 0:
            obj.parent = made[n.parent]
        else:
            roots.append(obj)
        obj.matrix_parent_inverse = Matrix.Identity(4)
        obj.matrix_basis = _matrix(n, unit)
        made.append(obj)
    return roots
