"""The operators an ONNX file uses, read from its protobuf wire format (no ``onnx`` package needed: it is not
installed next to Blender).

Walks ``ModelProto.graph`` (field 7) and ``ModelProto.functions`` (25), every ``GraphProto.node`` (1) and
``FunctionProto.node`` (7), and the subgraphs held in node attributes (``AttributeProto.g`` 6, ``graphs`` 11),
iteratively. Tensors and every other field are skipped by their length, so the cost is in the structure, not the
weights.
"""

from __future__ import annotations

MAX_NODES = 1_000_000
MAX_NESTING = 64

# message kind -> {field number: message kind it holds}; "op" marks NodeProto.op_type (a string)
_CHILDREN = {
    "model": {7: "graph", 25: "function"},
    "graph": {1: "node"},
    "function": {7: "node"},
    "node": {4: "op", 5: "attribute"},
    "attribute": {6: "graph", 11: "graph"},
}


class OnnxWireError(ValueError):
    """Bytes that are not a well-formed ONNX protobuf message."""


def _varint(data: memoryview, pos: int, end: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= end or shift > 63:
            raise OnnxWireError("truncated or overlong varint")
        b = data[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, pos
        shift += 7


def operators(data: bytes) -> dict[str, int]:
    """Operator type -> number of nodes using it, over the main graph, functions and every subgraph."""
    view = memoryview(data)
    counts: dict[str, int] = {}
    nodes = 0
    stack = [("model", 0, len(data), 0)]
    while stack:
        kind, pos, end, depth = stack.pop()
        children = _CHILDREN[kind]
        while pos < end:
            tag, pos = _varint(view, pos, end)
            field, wire = tag >> 3, tag & 7
            if wire == 0:
                _, pos = _varint(view, pos, end)
            elif wire == 1:
                pos += 8
            elif wire == 5:
                pos += 4
            elif wire == 2:
                size, pos = _varint(view, pos, end)
                if pos + size > end:
                    raise OnnxWireError("a field runs past the end of its message")
                child = children.get(field)
                if child == "op":
                    op = bytes(view[pos:pos + size]).decode("utf-8", "replace")
                    counts[op] = counts.get(op, 0) + 1
                    nodes += 1
                    if nodes > MAX_NODES:
                        raise OnnxWireError(f"more than {MAX_NODES} nodes")
                elif child is not None:
                    if depth >= MAX_NESTING:
                        raise OnnxWireError(f"subgraphs nested more than {MAX_NESTING} deep")
                    stack.append((child, pos, pos + size, depth + 1))
                pos += size
            else:
                raise OnnxWireError(f"unsupported protobuf wire type {wire}")
            if pos > end:
                raise OnnxWireError("a field runs past the end of its message")
    return counts
