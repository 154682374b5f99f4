"""Arithmetic on Geometry Nodes sockets: write a formula in Python, get the nodes that compute it.

`Field` wraps an output socket of a node tree; ``a + b``, ``a * 2.0``,
``1.0 - a`` and :class:`NodeOps` (length, normalize, scale, maximum, ...)
add Math / Vector Math nodes and return the new output. The core's formulas
that take an `ops` argument (core.rope_curve.knot_handles) then build the
tree that evaluates them, so the curve Blender draws is the one the core
computes and its tests measure.

Sockets are found by identifier, not by name or position: names and the order
of inputs differ between Blender 4.2 and 5.0 ("Geometry" vs "Curve", Evaluate
at Index's Index before or after Value).
"""

from __future__ import annotations


def socket(sockets, identifier):
    """The enabled socket of `sockets` (node.inputs / node.outputs) with this identifier."""
    for s in sockets:
        if s.identifier == identifier and s.enabled:
            return s
    for s in sockets:
        if s.identifier == identifier:
            return s
    raise KeyError(f"no socket {identifier!r} among {[s.identifier for s in sockets]}")


class Nodes:
    """Makes nodes in one tree, laid out left to right in the order they are made."""

    def __init__(self, tree):
        self.tree = tree
        self._x = 0.0

    def new(self, bl_idname, inputs=None, **props):
        """A new node with `props` set (before inputs: data types decide the sockets), inputs
        {identifier: value or Field or socket} connected or set."""
        node = self.tree.nodes.new(bl_idname)
        node.location = (self._x, 0.0)
        self._x += 40.0
        for name, value in props.items():
            setattr(node, name, value)
        for identifier, value in (inputs or {}).items():
            self.connect(value, socket(node.inputs, identifier))
        return node

    def connect(self, value, to_socket):
        """Link a Field or an output socket into `to_socket`, or set its default value."""
        if isinstance(value, Field):
            value = value.socket
        if hasattr(value, "is_output"):
            self.tree.links.new(value, to_socket)
        else:
            to_socket.default_value = value

    def math(self, operation, *values):
        node = self.new("ShaderNodeMath", operation=operation)
        for identifier, value in zip(("Value", "Value_001", "Value_002"), values, strict=False):
            self.connect(value, socket(node.inputs, identifier))
        return Field(self, socket(node.outputs, "Value"), vector=False)

    def vector_math(self, operation, *values, output="Vector"):
        node = self.new("ShaderNodeVectorMath", operation=operation)
        for identifier, value in zip(("Vector", "Vector_001"), values, strict=False):
            self.connect(value, socket(node.inputs, identifier))
        return Field(self, socket(node.outputs, output), vector=output == "Vector")

    def scale(self, vector, factor):
        node = self.new("ShaderNodeVectorMath", operation='SCALE')
        self.connect(vector, socket(node.inputs, "Vector"))
        self.connect(factor, socket(node.inputs, "Scale"))
        return Field(self, socket(node.outputs, "Vector"), vector=True)


class Field:
    """One output socket, with Python's arithmetic building the nodes that combine it."""

    def __init__(self, nodes: Nodes, output_socket, vector: bool):
        self.nodes = nodes
        self.socket = output_socket
        self.vector = vector

    def _binary(self, operation, other, swap=False):
        a, b = (other, self) if swap else (self, other)
        if self.vector:
            if not isinstance(other, Field) or not other.vector:
                if operation == 'MULTIPLY':
                    return self.nodes.scale(self, other)
                raise TypeError(f"{operation} of a vector and a number: use NodeOps.scale")
            return self.nodes.vector_math(operation, a, b)
        return self.nodes.math(operation, a, b)

    def __add__(self, other):
        return self._binary('ADD', other)

    __radd__ = __add__

    def __sub__(self, other):
        return self._binary('SUBTRACT', other)

    def __rsub__(self, other):
        return self._binary('SUBTRACT', other, swap=True)

    def __mul__(self, other):
        return self._binary('MULTIPLY', other)

    __rmul__ = __mul__

    def __truediv__(self, other):
        return self._binary('DIVIDE', other)

    def __rtruediv__(self, other):
        return self._binary('DIVIDE', other, swap=True)


class NodeOps:
    """The `ops` of core.rope_curve for node sockets (see core.rope_curve.NumpyOps)."""

    def __init__(self, nodes: Nodes):
        self.nodes = nodes

    def length(self, v):
        return self.nodes.vector_math('LENGTH', v, output="Value")

    def normalize(self, v):
        return self.nodes.vector_math('NORMALIZE', v)

    def scale(self, v, x):
        return self.nodes.scale(v, x)

    def maximum(self, a, b):
        return self.nodes.math('MAXIMUM', a, b)

    def minimum(self, a, b):
        return self.nodes.math('MINIMUM', a, b)

    def sqrt(self, x):
        return self.nodes.math('SQRT', x)

    def cos(self, x):
        return self.nodes.math('COSINE', x)
