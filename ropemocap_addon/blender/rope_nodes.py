"""The Geometry Nodes group that turns a rope's hooked knots into a tube: "Rope Mocap Rope".

Its input is the rope object's own mesh, whose vertices the Hook modifiers
before it have moved onto the trace empties (and the rope's two ends): a
chain of knots joined by edges, plus one loose "status probe" vertex per trace
that a shape key lifts to z = 1 while that trace is invented (the shape key's
value is driven by the trace empty's ``ropemocap_invented``). Static point
attributes written by build_rope say what each vertex is:

* ``rope_before``, ``rope_after`` (int): the vertex index of the previous and
  next knot (itself at the rope's ends);
* ``rope_rest_before``, ``rope_rest_after`` (float, metres): rest length of
  the segment before and after the knot (0: as long as its chord);
* ``rope_probe`` (int): the status probe vertex of the knot's trace;
* ``rope_marker`` (float): 1 on the knots that are trace points (a marker ball).

The group computes each knot's Bezier handles with
core.rope_curve.knot_handles (the same function the core's tests measure),
makes a Bezier spline of them, evaluates it at the Resolution input (steps
per segment), sweeps a circle of the Radius input along it, puts a ball of
Radius x Marker Scale on every trace point, and gives the faces near an
invented trace the Invented Material, the rest the Rope Material. The
attribute ``invented`` (0..1 along the rope) is left on the mesh for shaders.
"""

from __future__ import annotations

import bpy

from ..core import rope_curve
from .node_math import Field, NodeOps, Nodes, socket

GROUP_NAME = "Rope Mocap Rope"
#: bumped when the tree changes: an older group in a file is rebuilt
VERSION = 1

#: (name, socket type, default, min, max, description) of the group's inputs after Geometry
INPUTS = (
    ("Resolution", "NodeSocketInt", 12, 1, 64, "Curve points drawn between two rope markers"),
    ("Radius", "NodeSocketFloat", 0.005, 0.0, 1.0, "Radius of the rope's tube, in metres"),
    ("Marker Scale", "NodeSocketFloat", 2.0, 0.0, 100.0,
     "Radius of the ball drawn on each marker, as a multiple of the rope's radius (0: no balls)"),
    ("Rope Material", "NodeSocketMaterial", None, None, None, "Material of the rope where it was seen"),
    ("Invented Material", "NodeSocketMaterial", None, None, None,
     "Material of the rope near a marker the tracker had to invent"),
)


def input_identifier(group, name: str) -> str:
    """The modifier key (``modifier[key]``) of the group input called `name`."""
    for item in group.interface.items_tree:
        if getattr(item, "in_out", None) == 'INPUT' and item.name == name:
            return item.identifier
    raise KeyError(f"{group.name} has no input {name!r}")


def rope_group():
    """The shared node group (made, or rebuilt when it is from another version of the add-on)."""
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is not None and group.get("ropemocap_version") == VERSION:
        return group
    if group is None:
        group = bpy.data.node_groups.new(GROUP_NAME, 'GeometryNodeTree')
    group.nodes.clear()
    group.interface.clear()
    _build(group)
    group["ropemocap_version"] = VERSION
    return group


def _interface(group):
    group.interface.new_socket(name="Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    for name, kind, default, low, high, description in INPUTS:
        item = group.interface.new_socket(name=name, in_out='INPUT', socket_type=kind)
        item.description = description
        if default is not None:
            item.default_value = default
            item.min_value, item.max_value = low, high
    group.interface.new_socket(name="Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    if hasattr(group, "is_modifier"):
        group.is_modifier = True


def _build(group):
    _interface(group)
    nodes = Nodes(group)
    ops = NodeOps(nodes)
    given = nodes.new("NodeGroupInput")
    out = nodes.new("NodeGroupOutput")

    def given_socket(name):
        return socket(given.outputs, input_identifier(group, name))

    def attribute(name, data_type):
        node = nodes.new("GeometryNodeInputNamedAttribute", {"Name": name}, data_type=data_type)
        return Field(nodes, socket(node.outputs, "Attribute"), vector=data_type == 'FLOAT_VECTOR')

    def at_index(value, index, data_type):
        node = nodes.new("GeometryNodeFieldAtIndex", {"Value": value, "Index": index}, data_type=data_type,
                         domain='POINT')
        return Field(nodes, socket(node.outputs, "Value"), vector=data_type == 'FLOAT_VECTOR')

    def store(geometry, name, value, data_type):
        node = nodes.new("GeometryNodeStoreNamedAttribute", {"Geometry": geometry, "Name": name, "Value": value},
                         data_type=data_type, domain='POINT')
        return socket(node.outputs, "Geometry")

    position = Field(nodes, socket(nodes.new("GeometryNodeInputPosition").outputs, "Position"), vector=True)
    before = at_index(position, attribute("rope_before", 'INT'), 'FLOAT_VECTOR')
    after = at_index(position, attribute("rope_after", 'INT'), 'FLOAT_VECTOR')
    left, right = rope_curve.knot_handles(before, position, after, attribute("rope_rest_before", 'FLOAT'),
                                          attribute("rope_rest_after", 'FLOAT'), ops)
    height = nodes.new("ShaderNodeSeparateXYZ", {"Vector": position})
    invented = at_index(Field(nodes, socket(height.outputs, "Z"), vector=False), attribute("rope_probe", 'INT'),
                        'FLOAT')

    knots = given_socket("Geometry")
    knots = store(knots, "rope_left", left, 'FLOAT_VECTOR')
    knots = store(knots, "rope_right", right, 'FLOAT_VECTOR')
    knots = store(knots, "invented", invented, 'FLOAT')

    curve = socket(nodes.new("GeometryNodeMeshToCurve", {"Mesh": knots}).outputs, "Curve")
    curve = socket(nodes.new("GeometryNodeCurveSplineType", {"Curve": curve}, spline_type='BEZIER').outputs, "Curve")
    curve = socket(nodes.new("GeometryNodeCurveSetHandles", {"Curve": curve}, handle_type='FREE',
                             mode={'LEFT', 'RIGHT'}).outputs, "Curve")
    for side, name in (('LEFT', "rope_left"), ('RIGHT', "rope_right")):
        curve = socket(nodes.new("GeometryNodeSetCurveHandlePositions",
                                 {"Curve": curve, "Position": attribute(name, 'FLOAT_VECTOR')}, mode=side).outputs,
                       "Curve")
    curve = nodes.new("GeometryNodeSetSplineResolution", {"Geometry": curve, "Resolution": given_socket("Resolution")})
    profile = nodes.new("GeometryNodeCurvePrimitiveCircle", {"Resolution": 12, "Radius": given_socket("Radius")},
                        mode='RADIUS')
    tube = nodes.new("GeometryNodeCurveToMesh", {"Curve": curve.outputs[0], "Profile Curve": profile.outputs[0],
                                                 "Fill Caps": True})

    ball_radius = Field(nodes, given_socket("Radius"), vector=False) * Field(nodes, given_socket("Marker Scale"),
                                                                             vector=False)
    ball = nodes.new("GeometryNodeMeshIcoSphere", {"Radius": ball_radius, "Subdivisions": 2})
    balls = nodes.new("GeometryNodeInstanceOnPoints", {"Points": knots, "Selection": attribute("rope_marker", 'FLOAT'),
                                                       "Instance": socket(ball.outputs, "Mesh")})
    balls = nodes.new("GeometryNodeRealizeInstances", {"Geometry": socket(balls.outputs, "Instances")})

    joined = nodes.new("GeometryNodeJoinGeometry")
    for part in (socket(tube.outputs, "Mesh"), socket(balls.outputs, "Geometry")):
        nodes.connect(part, joined.inputs[0])
    seen = nodes.new("GeometryNodeSetMaterial", {"Geometry": socket(joined.outputs, "Geometry"),
                                                 "Material": given_socket("Rope Material")})
    near_invented = nodes.new("FunctionNodeCompare", {"A": attribute("invented", 'FLOAT'), "B": 0.5},
                              data_type='FLOAT', operation='GREATER_THAN')
    marked = nodes.new("GeometryNodeSetMaterial", {"Geometry": socket(seen.outputs, "Geometry"),
                                                   "Selection": socket(near_invented.outputs, "Result"),
                                                   "Material": given_socket("Invented Material")})
    smooth = nodes.new("GeometryNodeSetShadeSmooth", {"Geometry": socket(marked.outputs, "Geometry")})
    nodes.connect(smooth.outputs[0], out.inputs[0])
    out.location = (nodes._x + 200.0, 0.0)
