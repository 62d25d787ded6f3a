// B-rep helpers: BinTools to and from memory, and the geometric signature of a part.
#pragma once
#include "common.hpp"
#include <TopoDS_Shape.hxx>

namespace cadmesh {
rust::Vec<uint8_t> encode_shape(const TopoDS_Shape& shape);
TopoDS_Shape decode_shape(rust::Slice<const uint8_t> bytes);
// Fills the counts, surface-type histogram, mass properties and bounds of `proto`. Leaves a
// coarse triangulation on `shape`'s faces: serialize the shape first.
void describe_shape(TopoDS_Shape shape, XPrototype& proto);
}  // namespace cadmesh
