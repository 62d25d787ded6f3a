// The chord error and normal deviation of one face's triangulation against its exact surface.
#pragma once

#include <Poly_Triangulation.hxx>
#include <TopLoc_Location.hxx>
#include <TopoDS_Face.hxx>

namespace cadmesh {

struct FaceCheck {
  // Largest distance from the triangles to the surface, model units.
  double chord_error = 0.0;
  // Largest angle between a triangle's normal and the surface's normal under it, degrees.
  double normal_deviation_deg = 0.0;
};

// Samples every triangle of `tri` (its corners' barycentric mix: centre, edge midpoints, and
// three points between centre and corners) and projects onto the face's surface, from the
// (u, v) mixed the same way (a local search: the sample lies close to that point), each sample
// that could still raise the face's largest error.
// `tolerance` (the chord tolerance meshing was given) only decides which samples deserve a
// second, global projection (those the local search finds beyond it).
FaceCheck measure_face(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri,
                       const TopLoc_Location& loc, double tolerance);

// Triangles of `tri` that fold over the surface: a normal more than 90° from the surface's at
// the triangle's (u, v) centre (both in the surface's own orientation, as `measure_face` takes
// them), or three distinct corners in a line. Two corners at one point (a pole's nodes) make a
// segment the weld drops, not counted; nor is a centre where the surface has no normal.
int folded_triangles(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri, const TopLoc_Location& loc);

}  // namespace cadmesh
