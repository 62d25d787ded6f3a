// The C++ side of the cadmesh OCCT bridge. Every entry point catches OCCT's Standard_Failure
// and rethrows it as std::runtime_error with OCCT's message, which cxx turns into a Rust Err.
#pragma once
#include "rust/cxx.h"
#include <cstdint>
#include <memory>

#include <TopoDS_Shape.hxx>

namespace cadmesh {
struct XDocument;
struct XMeshParams;
struct XPartMesh;
struct XFixturePart;
struct XFixtureInstance;
struct ProgressSink;

// A decoded B-rep, owned by Rust (the workers' cache of decoded shapes).
struct XShape {
  TopoDS_Shape shape;
};

rust::String occt_version();
XDocument read_step(rust::Slice<const uint8_t> data, rust::Str file_name, rust::Str directory,
                    const ProgressSink& progress);
std::unique_ptr<XShape> decode_brep(rust::Slice<const uint8_t> brep);
XPartMesh tessellate_shape(XShape& shape, const XMeshParams& params, const ProgressSink& progress);
void write_large_step(rust::Str path, uint32_t parts, uint32_t bodies, uint32_t fasteners);
void write_fixture_step(rust::Str path, rust::Str assembly_name, const rust::Vec<rust::String>& group_names,
                        const rust::Vec<XFixturePart>& parts, const rust::Vec<XFixtureInstance>& instances);
}  // namespace cadmesh
