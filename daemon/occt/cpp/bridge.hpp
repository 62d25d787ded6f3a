// The C++ side of the cadmesh OCCT bridge. Every entry point catches OCCT's Standard_Failure
// and rethrows it as std::runtime_error with OCCT's message, which cxx turns into a Rust Err.
#pragma once
#include "rust/cxx.h"
#include <cstdint>

namespace cadmesh {
struct XDocument;
struct XMeshParams;
struct XPartMesh;
struct XFixturePart;
struct XFixtureInstance;
struct ProgressSink;

rust::String occt_version();
XDocument read_step(rust::Slice<const uint8_t> data, rust::Str file_name, const ProgressSink& progress);
XPartMesh tessellate(rust::Slice<const uint8_t> brep, const XMeshParams& params, const ProgressSink& progress);
void write_fixture_step(rust::Str path, rust::Str assembly_name, const rust::Vec<rust::String>& group_names,
                        const rust::Vec<XFixturePart>& parts, const rust::Vec<XFixtureInstance>& instances);
}  // namespace cadmesh
