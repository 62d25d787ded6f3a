// A triangulation of a face made by cadmesh rather than BRepMesh — for a face BRepMesh left
// without one, for a largest edge, for planar faces from their boundary alone: its boundary
// taken from the nodes BRepMesh put on its edges (so it welds to its neighbours without a
// crack), triangulated in the face's parameter plane by spade (fill.rs), refined until the
// chord and angle tolerances hold at the triangles' centres.
#pragma once

#include "cadmesh-occt/src/bridge.rs.h"

#include <Poly_Triangulation.hxx>
#include <TopLoc_Location.hxx>
#include <TopTools_IndexedDataMapOfShapeListOfShape.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS_Face.hxx>

#include <string>
#include <vector>

namespace cadmesh {

struct FilledFace {
  // Null when the face could not be filled; `failure` says why.
  Handle(Poly_Triangulation) tri;
  // The frame `tri`'s nodes are in (the face's surface location), as BRep_Tool hands a
  // triangulation out.
  TopLoc_Location loc;
  // The face's nodes on each of its edges, in the edge's parameter order (as BRepMesh reports
  // them), `face` already set.
  std::vector<XEdgeNodes> edges;
  std::string failure;
};

// `face` is number `face_index` of the shape; `edge_faces` maps every edge of the shape to the
// faces it bounds, `edges` numbers the edges. `deflection` and `angle` (radians) are the
// meshing's tolerances, `max_edge` the largest triangle edge (0 for none); at most
// `max_triangles` are made. The edge nodes are the face's own triangulation's where it has one
// (triangulated again), else a neighbour's, else the edge discretized here.
FilledFace fill_face(const TopoDS_Face& face, uint32_t face_index,
                     const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces,
                     const TopTools_IndexedMapOfShape& edges, double deflection, double angle, double max_edge,
                     size_t max_triangles);

// A face with no area to triangulate: its boundary nodes (the neighbours', as `fill_face` takes
// them) run out and back along themselves, so the neighbours' meshes meet across it and the
// weld has no opening there — a sliver narrower than the nodes' spacing (trj3's). Returns the
// largest distance from the face (sampled inside and along its edges) to that boundary, the
// chord error of representing it by no triangles; -1 when the boundary encloses something, or
// no sample falls inside the face.
double collapsed_face_error(const TopoDS_Face& face, const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces,
                            const TopTools_IndexedMapOfShape& edges, double deflection, double angle);

}  // namespace cadmesh
