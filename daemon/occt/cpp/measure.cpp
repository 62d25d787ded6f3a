// Measured, not trusted: BRepMesh checks its deflection at the nodes it inserts, while the
// error that shows is between them. Each triangle is sampled inside and along its edges, and
// each sample's own (u, v) (mixed from the nodes', which the triangulation carries) gives a
// surface point whose distance bounds the sample's error from above. Samples are projected onto
// the exact surface in order of that bound, farthest first, with OCCT's local extremum search
// (Extrema_GenLocateExtPS) started from that (u, v), until the largest distance found reaches
// the next bound: the rest cannot change the face's error, which is the same as with every
// sample projected, for a fraction of the projections. The local search can settle on the wrong point where that (u, v) is a poor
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
#include <Precision.hxx>
#include <gp_Pln.hxx>
#include <gp_Vec.hxx>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <memory>
#include <vector>

namespace cadmesh {

namespace {

// Barycentric weights of the samples of one triangle: the centre, the three edge midpoints,
// and a point halfway between the centre and each corner.
constexpr double kSamples[7][3] = {
    {1.0 / 3, 1.0 / 3, 1.0 / 3}, {0.5, 0.5, 0.0},       {0.0, 0.5, 0.5},       {0.5, 0.0, 0.5},
    {2.0 / 3, 1.0 / 6, 1.0 / 6}, {1.0 / 6, 2.0 / 3, 1.0 / 6}, {1.0 / 6, 1.0 / 6, 2.0 / 3},
};

// One sample of a triangle: the point, the (u, v) it is measured from, an upper bound on its
// distance to the surface, and its triangle's unit normal.
struct Sample {
  gp_Pnt q;
  double u = 0.0;
  double v = 0.0;
  double bound = 0.0;
  gp_Vec facet;
  bool has_normal = false;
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
  // du x dv, which the triangulation's winding follows: the axis of a plane with an indirect
  // (left-handed) frame points the other way.
  const gp_Vec normal = gp_Vec(plane.XAxis().Direction()).Crossed(gp_Vec(plane.YAxis().Direction()));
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
  // Every sample first with its own (u, v): the distance to that surface point bounds the
  // distance to the surface from above, at the cost of one evaluation.
  std::vector<Sample> samples;
  samples.reserve(static_cast<size_t>(tri->NbTriangles()) * std::size(kSamples));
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
      Sample s;
      s.q = gp_Pnt(w[0] * p[0].X() + w[1] * p[1].X() + w[2] * p[2].X(),
                   w[0] * p[0].Y() + w[1] * p[1].Y() + w[2] * p[2].Y(),
                   w[0] * p[0].Z() + w[1] * p[1].Z() + w[2] * p[2].Z());
      s.u = w[0] * uv[0].X() + w[1] * uv[1].X() + w[2] * uv[2].X();
      s.v = w[0] * uv[0].Y() + w[1] * uv[1].Y() + w[2] * uv[2].Y();
      s.bound = s.q.Distance(surface.Value(s.u, s.v));
      s.facet = facet;
      s.has_normal = has_normal;
      samples.push_back(s);
    }
  }
  // Farthest bound first: once a projected distance reaches the next sample's bound, no
  // projection left can raise the face's largest error, so they are not run and the error is
  // the same as if every sample had been projected.
  std::sort(samples.begin(), samples.end(), [](const Sample& a, const Sample& b) { return a.bound > b.bound; });
  for (Sample& s : samples) {
    if (s.bound <= out.chord_error) break;
    double distance = s.bound;
    search.Perform(s.q, s.u, s.v, Standard_True);
    if (search.IsDone()) {
      const double found = std::sqrt(search.SquareDistance());
      if (found < distance) {
        distance = found;
        search.Point().Parameter(s.u, s.v);
      }
    }
    if (distance > tolerance) project_globally(s.q, s.u, s.v, distance);
    out.chord_error = std::max(out.chord_error, distance);
  }
  // The surface's normal at the point each sample settled on: its projection where it was
  // projected, else its own (u, v), no farther from the surface than the largest error.
  for (const Sample& s : samples) {
    if (!s.has_normal) continue;
    gp_Pnt at;
    gp_Vec du, dv;
    surface.D1(s.u, s.v, at, du, dv);
    gp_Vec normal = du.Crossed(dv);
    // At a pole or an apex the surface has no normal: nothing to compare there.
    if (normal.SquareMagnitude() < 1e-30) continue;
    normal.Normalize();
    out.normal_deviation_deg = std::max(out.normal_deviation_deg, degrees_between(normal, s.facet));
  }
  return out;
}

int folded_triangles(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri, const TopLoc_Location& loc) {
  if (BRep_Tool::Surface(face).IsNull() || !tri->HasUVNodes()) return 0;
  BRepAdaptor_Surface surface(face, Standard_True);
  const gp_Trsf trsf = loc.Transformation();
  int folded = 0;
  for (int t = 1; t <= tri->NbTriangles(); ++t) {
    int n[3];
    tri->Triangle(t).Get(n[0], n[1], n[2]);
    const gp_Pnt p0 = tri->Node(n[0]).Transformed(trsf);
    const gp_Pnt p1 = tri->Node(n[1]).Transformed(trsf);
    const gp_Pnt p2 = tri->Node(n[2]).Transformed(trsf);
    const gp_Vec facet = gp_Vec(p0, p1).Crossed(gp_Vec(p0, p2));
    // No area: relative to the triangle's size, so a small part is judged as a large one. Two
    // corners at one point (a pole's nodes) make a segment the weld drops; three distinct
    // corners in a line make a sliver that stays.
    const double size2 = std::max({p0.SquareDistance(p1), p1.SquareDistance(p2), p2.SquareDistance(p0)});
    if (facet.Magnitude() <= 1e-12 * size2) {
      const double tiny = Precision::SquareConfusion();
      if (p0.SquareDistance(p1) > tiny && p1.SquareDistance(p2) > tiny && p2.SquareDistance(p0) > tiny) folded += 1;
      continue;
    }
    const gp_Pnt2d uv = gp_Pnt2d((tri->UVNode(n[0]).XY() + tri->UVNode(n[1]).XY() + tri->UVNode(n[2]).XY()) / 3.0);
    gp_Pnt at;
    gp_Vec du, dv;
    surface.D1(uv.X(), uv.Y(), at, du, dv);
    const gp_Vec normal = du.Crossed(dv);
    if (normal.SquareMagnitude() < 1e-30) continue;
    if (facet.Dot(normal) < 0.0) folded += 1;
  }
  return folded;
}

}  // namespace cadmesh
