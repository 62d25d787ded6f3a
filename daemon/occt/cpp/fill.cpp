// Faces BRepMesh gives up on (no triangulation at all: a hole in a mesh that should be closed),
// triangulated here. The boundary is what the neighbours already have: for each edge of the
// face, the nodes the neighbouring face's triangulation put on it (its PolygonOnTriangulation,
// with their edge parameters), placed in this face's (u, v) through the edge's curve on this
// face; an edge no meshed neighbour shares is discretized here with the same tolerances. The
// loops go to spade (fill.rs) in (u, v) scaled by the surface's metric at the face's centre, so
// its Delaunay triangles are about as well shaped on the surface as in the plane. Then rounds of
// refinement: every triangle whose centre strays from the surface by more than the chord
// tolerance, or whose normal turns from the surface's by more than the angle, gets its centre
// added and the face is triangulated again — the boundary never moves, so the weld stays exact.
#include "fill.hpp"

#include <BRepAdaptor_Curve.hxx>
#include <BRepAdaptor_Surface.hxx>
#include <BRepTools.hxx>
#include <BRepTools_WireExplorer.hxx>
#include <BRep_Tool.hxx>
#include <GCPnts_TangentialDeflection.hxx>
#include <Geom2d_Curve.hxx>
#include <GeomLProp_SLProps.hxx>
#include <Geom_Surface.hxx>
#include <Poly_PolygonOnTriangulation.hxx>
#include <Precision.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_ListOfShape.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Edge.hxx>
#include <TopoDS_Vertex.hxx>
#include <TopoDS_Wire.hxx>

#include <algorithm>
#include <cmath>

namespace cadmesh {

namespace {

// Refinement rounds at most; each adds the centres of the triangles still out of tolerance.
constexpr int kRounds = 10;
// Smallest angle spade's first round refines to (degrees): no slivers where there is room.
constexpr double kQualityAngleDeg = 20.0;

// One edge's nodes, in the face's frame, in increasing edge parameter.
struct EdgeNodes {
  std::vector<gp_Pnt> points;
  std::vector<double> params;
};

EdgeNodes edge_nodes(const TopoDS_Edge& edge, const TopoDS_Face& face, const gp_Trsf& to_face,
                     const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces, double deflection,
                     double angle) {
  EdgeNodes out;
  if (BRep_Tool::Degenerated(edge)) {
    // A pole: one point in space, a line in (u, v). Nodes along the line keep the triangles
    // next to it from fanning into slivers.
    double f, l;
    BRep_Tool::Range(edge, face, f, l);
    const gp_Pnt p = BRep_Tool::Pnt(TopExp::FirstVertex(edge)).Transformed(to_face);
    constexpr int n = 9;
    for (int k = 0; k < n; ++k) {
      out.params.push_back(f + (l - f) * k / (n - 1));
      out.points.push_back(p);
    }
    return out;
  }
  if (edge_faces.Contains(edge)) {
    for (TopTools_ListIteratorOfListOfShape it(edge_faces.FindFromKey(edge)); it.More(); it.Next()) {
      const TopoDS_Face other = TopoDS::Face(it.Value());
      if (other.IsSame(face)) continue;
      TopLoc_Location other_loc;
      const Handle(Poly_Triangulation)& tri = BRep_Tool::Triangulation(other, other_loc);
      if (tri.IsNull() || tri->NbTriangles() == 0) continue;
      const Handle(Poly_PolygonOnTriangulation)& poly = BRep_Tool::PolygonOnTriangulation(edge, tri, other_loc);
      if (poly.IsNull() || !poly->HasParameters() || poly->NbNodes() < 2) continue;
      const gp_Trsf from_other = other_loc.Transformation();
      for (int k = 1; k <= poly->NbNodes(); ++k) {
        out.points.push_back(tri->Node(poly->Node(k)).Transformed(from_other).Transformed(to_face));
        out.params.push_back(poly->Parameter(k));
      }
      return out;
    }
  }
  BRepAdaptor_Curve curve(edge);
  GCPnts_TangentialDeflection sampler(curve, angle, deflection, 2);
  for (int k = 1; k <= sampler.NbPoints(); ++k) {
    out.points.push_back(sampler.Value(k).Transformed(to_face));
    out.params.push_back(sampler.Parameter(k));
  }
  return out;
}

// How long a unit step in u and in v is on the surface near the middle of the face (a pole
// or a degenerate point gives nothing: the neighbours are tried, then 1).
std::pair<double, double> metric_scale(const Handle(Geom_Surface)& surface, double u0, double u1, double v0,
                                       double v1) {
  double su = 0.0, sv = 0.0;
  int n = 0;
  for (const auto& [a, b] : {std::pair{0.5, 0.5}, {0.25, 0.25}, {0.75, 0.25}, {0.25, 0.75}, {0.75, 0.75}}) {
    GeomLProp_SLProps props(surface, u0 + (u1 - u0) * a, v0 + (v1 - v0) * b, 1, Precision::Confusion());
    const double du = props.D1U().Magnitude(), dv = props.D1V().Magnitude();
    if (du > 1e-12 && dv > 1e-12) {
      su += du;
      sv += dv;
      ++n;
    }
  }
  if (n == 0) return {1.0, 1.0};
  return {su / n, sv / n};
}

}  // namespace

FilledFace fill_face(const TopoDS_Face& face, uint32_t face_index,
                     const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces,
                     const TopTools_IndexedMapOfShape& edges, double deflection, double angle,
                     size_t max_triangles) {
  FilledFace out;
  TopLoc_Location surface_loc;
  const Handle(Geom_Surface) surface = BRep_Tool::Surface(face, surface_loc);
  if (surface.IsNull()) {
    out.failure = "it has no surface";
    return out;
  }
  out.loc = surface_loc;
  const gp_Trsf to_face = surface_loc.Transformation().Inverted();
  const double closing = std::max(BRep_Tool::MaxTolerance(face, TopAbs_VERTEX), Precision::Confusion());

  // The boundary loops: 3D points (face frame) and (u, v), one loop per wire.
  std::vector<gp_Pnt> points;
  std::vector<double> uv;
  std::vector<uint32_t> loop_ends;
  for (TopExp_Explorer wires(face, TopAbs_WIRE); wires.More(); wires.Next()) {
    const TopoDS_Wire wire = TopoDS::Wire(wires.Current());
    const size_t start = points.size();
    const size_t first_edge = out.edges.size();
    for (BRepTools_WireExplorer walk(wire, face); walk.More(); walk.Next()) {
      const TopoDS_Edge& edge = walk.Current();  // oriented as the wire runs
      double f, l;
      const Handle(Geom2d_Curve) pcurve = BRep_Tool::CurveOnSurface(edge, face, f, l);
      if (pcurve.IsNull()) {
        out.failure = "an edge has no curve on the face";
        return out;
      }
      const EdgeNodes nodes = edge_nodes(edge, face, to_face, edge_faces, deflection, angle);
      const size_t n = nodes.points.size();
      if (n < 2) {
        out.failure = "an edge could not be discretized";
        return out;
      }
      XEdgeNodes reported;
      reported.face = face_index;
      reported.edge = static_cast<uint32_t>(edges.FindIndex(edge) - 1);
      reported.degenerated = BRep_Tool::Degenerated(edge);
      std::vector<uint32_t> index(n);
      const bool backwards = edge.Orientation() == TopAbs_REVERSED;
      for (size_t s = 0; s < n; ++s) {
        const size_t k = backwards ? n - 1 - s : s;
        if (s == 0 && points.size() > start) {
          // The vertex the previous edge ended at.
          index[k] = static_cast<uint32_t>(points.size() - 1);
          continue;
        }
        const gp_Pnt2d q = pcurve->Value(nodes.params[k]);
        index[k] = static_cast<uint32_t>(points.size());
        points.push_back(nodes.points[k]);
        uv.push_back(q.X());
        uv.push_back(q.Y());
      }
      for (uint32_t i : index) reported.nodes.push_back(i);
      out.edges.push_back(std::move(reported));
    }
    // A closed wire ends at the vertex it started from: that node is the first one.
    const size_t last = points.size() - 1;
    if (points.size() >= start + 3 && points[last].Distance(points[start]) <= closing) {
      for (size_t e = first_edge; e < out.edges.size(); ++e) {
        for (uint32_t& i : out.edges[e].nodes) {
          if (i == last) i = static_cast<uint32_t>(start);
        }
      }
      points.pop_back();
      uv.resize(uv.size() - 2);
    }
    if (points.size() < start + 3) {
      out.failure = "a boundary loop has fewer than three nodes";
      return out;
    }
    loop_ends.push_back(static_cast<uint32_t>(points.size()));
  }
  if (loop_ends.empty()) {
    out.failure = "it has no boundary";
    return out;
  }

  double u0 = uv[0], u1 = uv[0], v0 = uv[1], v1 = uv[1];
  for (size_t k = 0; k < uv.size(); k += 2) {
    u0 = std::min(u0, uv[k]);
    u1 = std::max(u1, uv[k]);
    v0 = std::min(v0, uv[k + 1]);
    v1 = std::max(v1, uv[k + 1]);
  }
  if (!(u1 - u0 > Precision::PConfusion() && v1 - v0 > Precision::PConfusion())) {
    out.failure = "its boundary encloses no area in the surface's parameters";
    return out;
  }
  const auto [su, sv] = metric_scale(surface, u0, u1, v0, v1);
  // A plane's triangles need no inside points: flat, they are exact whatever their shape.
  const bool plane = BRepAdaptor_Surface(face, Standard_False).GetType() == GeomAbs_Plane;
  std::vector<double> scaled(uv.size());
  for (size_t k = 0; k < uv.size(); k += 2) {
    scaled[k] = uv[k] * su;
    scaled[k + 1] = uv[k + 1] * sv;
  }

  const size_t max_points = std::max<size_t>(max_triangles / 2, points.size() + 16);
  XUvTriangulation cdt;
  for (int round = 0;; ++round) {
    const uint32_t room = static_cast<uint32_t>(max_points - std::min(max_points, scaled.size() / 2));
    try {
      cdt = triangulate_uv(rust::Slice<const double>(scaled.data(), scaled.size()),
                           rust::Slice<const uint32_t>(loop_ends.data(), loop_ends.size()),
                           round == 0 && !plane ? kQualityAngleDeg : 0.0, room);
    } catch (const rust::Error& e) {
      out.failure = e.what();
      return out;
    }
    // The points refinement and the rounds added lie on the surface.
    for (size_t k = points.size(); k < cdt.points.size() / 2; ++k) {
      const double u = cdt.points[2 * k] / su, v = cdt.points[2 * k + 1] / sv;
      points.push_back(surface->Value(u, v));
      uv.push_back(u);
      uv.push_back(v);
    }
    if (cdt.triangles.empty()) {
      out.failure = "no triangle lies inside its boundary";
      return out;
    }
    const size_t triangles = cdt.triangles.size() / 3;
    if (round + 1 == kRounds || triangles >= max_triangles || points.size() >= max_points) break;
    std::vector<double> added;
    for (size_t t = 0; t < triangles; ++t) {
      const uint32_t a = cdt.triangles[3 * t], b = cdt.triangles[3 * t + 1], c = cdt.triangles[3 * t + 2];
      const double u = (uv[2 * a] + uv[2 * b] + uv[2 * c]) / 3.0;
      const double v = (uv[2 * a + 1] + uv[2 * b + 1] + uv[2 * c + 1]) / 3.0;
      GeomLProp_SLProps props(surface, u, v, 1, Precision::Confusion());
      const gp_XYZ centre = (points[a].XYZ() + points[b].XYZ() + points[c].XYZ()) / 3.0;
      bool out_of_tolerance = props.Value().XYZ().Subtracted(centre).Modulus() > deflection;
      const gp_XYZ normal = (points[b].XYZ() - points[a].XYZ()).Crossed(points[c].XYZ() - points[a].XYZ());
      if (!out_of_tolerance && props.IsNormalDefined() && normal.Modulus() > 0.0) {
        out_of_tolerance = gp_Vec(normal).Angle(gp_Vec(props.Normal())) > angle;
      }
      if (out_of_tolerance) {
        added.push_back(u * su);
        added.push_back(v * sv);
      }
    }
    if (added.empty()) break;
    scaled.assign(cdt.points.begin(), cdt.points.end());
    scaled.insert(scaled.end(), added.begin(), added.end());
  }

  const int nodes = static_cast<int>(points.size());
  const int triangles = static_cast<int>(cdt.triangles.size() / 3);
  Handle(Poly_Triangulation) tri = new Poly_Triangulation(nodes, triangles, Standard_True);
  for (int i = 0; i < nodes; ++i) {
    tri->SetNode(i + 1, points[i]);
    tri->SetUVNode(i + 1, gp_Pnt2d(uv[2 * i], uv[2 * i + 1]));
  }
  for (int t = 0; t < triangles; ++t) {
    // Counter-clockwise in (u, v): along du x dv, the surface's own orientation, as BRepMesh's.
    tri->SetTriangle(t + 1, Poly_Triangle(static_cast<int>(cdt.triangles[3 * t]) + 1,
                                          static_cast<int>(cdt.triangles[3 * t + 1]) + 1,
                                          static_cast<int>(cdt.triangles[3 * t + 2]) + 1));
  }
  out.tri = tri;
  return out;
}

}  // namespace cadmesh
