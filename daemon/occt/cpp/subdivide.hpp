// One face's triangulation made finer where it strays from its surface, alone: its inside edges
// are split at their middle in (u, v) (the new node on the exact surface) until every triangle
// keeps within the chord tolerance. Its boundary edges are never split, so the face still welds
// to its neighbours node for node, and its first nodes stay the ones it had, so BRepMesh's
// polygons on the triangulation still index it.
#pragma once

#include <Poly_Triangulation.hxx>
#include <TopLoc_Location.hxx>
#include <TopoDS_Face.hxx>

#include <cstddef>

namespace cadmesh {

// A finer copy of `tri` (the triangulation of `face`, its nodes in the frame `loc`), or null
// when the face has no surface or (u, v) nodes or no split could be made. Splitting stops when
// every triangle's estimated error is within `tolerance`, or at `max_triangles`. The estimate
// is taken at a triangle's samples as `measure_face` takes them (the distance to the surface
// point of the sample's own (u, v), sharpened by a local projection where that is over), so
// the measurer, which has the last word, mostly agrees. A split is refused where one of its
// triangles would turn further from the surface's normal than `angle_deg` and the triangles it
// replaces.
Handle(Poly_Triangulation) subdivide_face(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri,
                                          const TopLoc_Location& loc, double tolerance, double angle_deg,
                                          size_t max_triangles);

}  // namespace cadmesh
