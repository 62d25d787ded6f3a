// Measured, not trusted: BRepMesh checks its deflection at the nodes it inserts, while the
// error that shows is between them. Each triangle is sampled inside and along its edges and
// every sample is projected onto the exact surface with OCCT's local extremum search
// (Extrema_GenLocateExtPS), started from the sample's own (u, v), which the triangulation
// carries per node. The local search can settle on the wrong point where that (u, v) is a poor
// guess — next to a pole, whose node has an arbitrary u — so a sample found farther than the
// tolerance is projected again globally (GeomAPI_ProjectPointOnSurf over the face's parameter
// range) and the nearer answer kept: a face is called over the tolerance only when both say
// so. Every answer is a distance to a point of the surface, so the report never understates
// the error.
//
// Both normals are taken in the surface's own orientation (the triangulation's winding follows
// du x dv): the face's orientation in the solid flips both alike, so it is left out.
#include "measure.hpp"

#include <BRepAdaptor_Surface.hxx>
#include <BRepTools.hxx>
#include <BRep_Tool.hxx>
#include <GeomAPI_ProjectPointOnSurf.hxx>
#include <Extrema_GenLocateExtPS.hxx>
#include <Extrema_POnSurf.hxx>
#include <gp_Pln.hxx>
#include <gp_Vec.hxx>

#include <algorithm>
#include <cmath>
#include <memory>

namespace cadmesh {

namespace {

// Barycentric weights of the samples of one triangle: the centre, the three edge midpoints,
// and a point halfway between the centre and each corner.
constexpr double kSamples[7][3] = {
    {1.0 / 3, 1.0 / 3, 1.0 / 3}, {0.5, 0.5, 0.0},       {0.0, 0.5, 0.5},       {0.5, 0.0, 0.5},
    {2.0 / 3, 1.0 / 6, 1.0 / 6}, {1.0 / 6, 2.0 / 3, 1.0 / 6}, {1.0 / 6, 1.0 / 6, 2.0 / 3},
};

constexpr double kPi = 3.14159265358979323846;

double degrees_between(const gp_Vec& a, const gp_Vec& b) {
  return std::acos(std::clamp(a.Dot(b), -1.0, 1.0)) * 180.0 / kPi;
}

// A plane needs no projection: a triangle between nodes lies no farther from it than its
// farthest corner, and the plane's normal is one vector. Most faces of mechanical parts are
// planes, so this is most of the measuring saved.
FaceCheck measure_plane(const gp_Pln& plane, const Handle(Poly_Triangulation) & tri, const gp_Trsf& trsf) {
  FaceCheck out;
  const gp_Vec normal(plane.Axis().Direction());
  for (int i = 1; i <= tri->NbNodes(); ++i) {
    out.chord_error = std::max(out.chord_error, plane.Distance(tri->Node(i).Transformed(trsf)));
  }
  for (int t = 1; t <= tri->NbTriangles(); ++t) {
    int n[3];
    tri->Triangle(t).Get(n[0], n[1], n[2]);
    const gp_Pnt p0 = tri->Node(n[0]).Transformed(trsf);
    gp_Vec facet = gp_Vec(p0, tri->Node(n[1]).Transformed(trsf))
                       .Crossed(gp_Vec(p0, tri->Node(n[2]).Transformed(trsf)));
    if (facet.SquareMagnitude() < 1e-30) continue;
    facet.Normalize();
    out.normal_deviation_deg = std::max(out.normal_deviation_deg, degrees_between(normal, facet));
  }
  return out;
}

}  // namespace

FaceCheck measure_face(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri,
                       const TopLoc_Location& loc, double tolerance) {
  FaceCheck out;
  if (BRep_Tool::Surface(face).IsNull() || !tri->HasUVNodes()) return out;
  // The adaptor evaluates in the part's frame (with the face's location), where the
  // transformed nodes are.
  BRepAdaptor_Surface surface(face, Standard_True);
  const gp_Trsf trsf = loc.Transformation();
  if (surface.GetType() == GeomAbs_Plane) return measure_plane(surface.Plane(), tri, trsf);
  Extrema_GenLocateExtPS search(surface);
  // Made on first use: most faces never need it.
  std::unique_ptr<GeomAPI_ProjectPointOnSurf> global;
  const auto project_globally = [&](const gp_Pnt& q, double& u, double& v, double& distance) {
    if (!global) {
      double u0, u1, v0, v1;
      BRepTools::UVBounds(face, u0, u1, v0, v1);
      global = std::make_unique<GeomAPI_ProjectPointOnSurf>();
      global->Init(BRep_Tool::Surface(face), u0, u1, v0, v1);
    }
    global->Perform(q);
    if (global->IsDone() && global->NbPoints() > 0 && global->LowerDistance() < distance) {
      distance = global->LowerDistance();
      global->LowerDistanceParameters(u, v);
    }
  };
  for (int t = 1; t <= tri->NbTriangles(); ++t) {
    int n[3];
    tri->Triangle(t).Get(n[0], n[1], n[2]);
    gp_Pnt p[3];
    gp_Pnt2d uv[3];
    for (int k = 0; k < 3; ++k) {
      p[k] = tri->Node(n[k]).Transformed(trsf);
      uv[k] = tri->UVNode(n[k]);
    }
    gp_Vec facet = gp_Vec(p[0], p[1]).Crossed(gp_Vec(p[0], p[2]));
    const bool has_normal = facet.SquareMagnitude() > 1e-30;
    if (has_normal) facet.Normalize();
    for (const auto& w : kSamples) {
      const gp_Pnt q(w[0] * p[0].X() + w[1] * p[1].X() + w[2] * p[2].X(),
                     w[0] * p[0].Y() + w[1] * p[1].Y() + w[2] * p[2].Y(),
                     w[0] * p[0].Z() + w[1] * p[1].Z() + w[2] * p[2].Z());
      double u = w[0] * uv[0].X() + w[1] * uv[1].X() + w[2] * uv[2].X();
      double v = w[0] * uv[0].Y() + w[1] * uv[1].Y() + w[2] * uv[2].Y();
      double distance = q.Distance(surface.Value(u, v));
      search.Perform(q, u, v, Standard_True);
      if (search.IsDone()) {
        const double found = std::sqrt(search.SquareDistance());
        if (found < distance) {
          distance = found;
          search.Point().Parameter(u, v);
        }
      }
      if (distance > tolerance) project_globally(q, u, v, distance);
      out.chord_error = std::max(out.chord_error, distance);
      if (!has_normal) continue;
      gp_Pnt s;
      gp_Vec du, dv;
      surface.D1(u, v, s, du, dv);
      gp_Vec normal = du.Crossed(dv);
      // At a pole or an apex the surface has no normal: nothing to compare there.
      if (normal.SquareMagnitude() < 1e-30) continue;
      normal.Normalize();
      out.normal_deviation_deg = std::max(out.normal_deviation_deg, degrees_between(normal, facet));
    }
  }
  return out;
}

}  // namespace cadmesh
