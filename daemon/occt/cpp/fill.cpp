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
//
// The same code triangulates faces BRepMesh did mesh, on its own edge nodes, when a largest
// edge is asked for (BRepMesh has none: each edge is split alike on both of its faces, spade
// refines to the area of an equilateral triangle of that side, and the middle of any edge still
// too long is added) and for planar faces from their boundary alone.
#include "fill.hpp"

#include <BRepAdaptor_Curve.hxx>
#include <BRepAdaptor_Surface.hxx>
#include <BRepTools.hxx>
#include <BRepTools_WireExplorer.hxx>
#include <BRepTopAdaptor_FClass2d.hxx>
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
#include <array>
#include <cmath>
#include <limits>
#include <map>

namespace cadmesh {

namespace {

// Refinement rounds at most; each adds the centres of the triangles still out of tolerance.
constexpr int kRounds = 12;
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
  // The face's own triangulation first (a face triangulated again keeps its nodes), then a
  // neighbour's.
  std::vector<TopoDS_Face> sources{face};
  if (edge_faces.Contains(edge)) {
    for (TopTools_ListIteratorOfListOfShape it(edge_faces.FindFromKey(edge)); it.More(); it.Next()) {
      if (!it.Value().IsSame(face)) sources.push_back(TopoDS::Face(it.Value()));
    }
  }
  for (const TopoDS_Face& other : sources) {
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
  BRepAdaptor_Curve curve(edge);
  GCPnts_TangentialDeflection sampler(curve, angle, deflection, 2);
  for (int k = 1; k <= sampler.NbPoints(); ++k) {
    out.points.push_back(sampler.Value(k).Transformed(to_face));
    out.params.push_back(sampler.Parameter(k));
  }
  return out;
}

// `nodes` with nodes added on the edge's own curve between any two farther apart than
// `max_edge`, halving the parameter interval until every piece is short enough (a curve's
// parameter need not run evenly along it). Both faces of an edge split it alike, from the same
// nodes by the same rule.
void split_longer_than(EdgeNodes& nodes, const TopoDS_Edge& edge, const gp_Trsf& to_face, double max_edge) {
  if (!(max_edge > 0.0) || BRep_Tool::Degenerated(edge) || nodes.points.size() < 2) return;
  BRepAdaptor_Curve curve(edge);
  EdgeNodes out;
  // Pieces of (parameter, point) still to emit, last first.
  std::vector<std::pair<double, gp_Pnt>> stack;
  for (size_t k = 0; k + 1 < nodes.points.size(); ++k) {
    out.points.push_back(nodes.points[k]);
    out.params.push_back(nodes.params[k]);
    double t0 = nodes.params[k];
    gp_Pnt p0 = nodes.points[k];
    stack.assign(1, {nodes.params[k + 1], nodes.points[k + 1]});
    // Depth is bounded by the cap on nodes an edge may get.
    while (!stack.empty() && out.points.size() < 1000000) {
      const auto [t1, p1] = stack.back();
      if (p0.Distance(p1) <= max_edge) {
        stack.pop_back();
        if (!stack.empty()) {
          out.points.push_back(p1);
          out.params.push_back(t1);
        }
        t0 = t1;
        p0 = p1;
        continue;
      }
      const double tm = (t0 + t1) / 2.0;
      stack.push_back({tm, curve.Value(tm).Transformed(to_face)});
    }
  }
  out.points.push_back(nodes.points.back());
  out.params.push_back(nodes.params.back());
  nodes = std::move(out);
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

// A face's boundary as its neighbours' meshes have it: per wire, a loop of nodes (in the
// face's frame; the last node joins the first) with their (u, v); and the nodes on each edge, as
// indices into the loops. `failure` says why it could not be had.
struct Boundary {
  std::vector<gp_Pnt> points;
  std::vector<double> uv;
  std::vector<uint32_t> loop_ends;
  // Per loop: its wire does not close in space (its last edge ends away from where its first
  // began, a defect of the file); the segment joining its ends is then no edge of any mesh.
  std::vector<char> open;
  std::vector<XEdgeNodes> edges;
  std::string failure;
};

// One edge of a wire as the face's boundary takes it: its nodes and its curve on the face.
struct WireEdge {
  TopoDS_Edge edge;  // oriented as the wire runs
  Handle(Geom2d_Curve) pcurve;
  EdgeNodes nodes;
};

// Rounds of splitting crossed segments at most, and nodes added in all.
constexpr int kUntangleRounds = 16;
constexpr size_t kUntangleNodes = 4096;

// Whether segments (a, b) and (c, d) in (u, v) cross properly: each one's ends strictly on
// both sides of the other (segments meeting at a shared node do not).
bool cross(const gp_Pnt2d& a, const gp_Pnt2d& b, const gp_Pnt2d& c, const gp_Pnt2d& d) {
  const auto side = [](const gp_Pnt2d& p, const gp_Pnt2d& q, const gp_Pnt2d& r) {
    return (q.X() - p.X()) * (r.Y() - p.Y()) - (q.Y() - p.Y()) * (r.X() - p.X());
  };
  const double eps = 1e-12 * a.Distance(b) * c.Distance(d);
  const double d1 = side(a, b, c), d2 = side(a, b, d), d3 = side(c, d, a), d4 = side(c, d, b);
  return ((d1 > eps && d2 < -eps) || (d1 < -eps && d2 > eps)) && ((d3 > eps && d4 < -eps) || (d3 < -eps && d4 > eps));
}

// Where an edge passes closer to another than its chords' sagitta — an outline within a hair of
// a hole (the rim-holed disk fixture), a coarse chord meeting a fine arc at a tangent (the
// upper-leg shell's face 228) — its chords cut across the other's in (u, v): the boundary is
// no simple polygon, which is why BRepMesh gave up on the face, and any triangulation of it
// folds or leaves a gap. The longer
// of two crossing segments (in space) is split at its parameter's middle, on the edge's own
// curve, until none cross: the chords shorten and the sagitta that made them cross goes with
// the square of their length. The neighbours get the new nodes through
// `cadmesh_geometry::conform`. Degenerated edges and seams (whose other copy in this face would
// lack the node) are not split.
void untangle(std::vector<WireEdge>& boundary, const TopoDS_Face& face, const gp_Trsf& to_face) {
  struct Segment {
    size_t edge, k;
    gp_Pnt2d a, b;
    double u0, u1;  // the segment's span in u, for the sweep
  };
  std::vector<char> splittable(boundary.size());
  for (size_t e = 0; e < boundary.size(); ++e) {
    splittable[e] = !BRep_Tool::Degenerated(boundary[e].edge) && !BRep_Tool::IsClosed(boundary[e].edge, face);
  }
  size_t added = 0;
  for (int round = 0; round < kUntangleRounds && added < kUntangleNodes; ++round) {
    std::vector<Segment> segments;
    for (size_t e = 0; e < boundary.size(); ++e) {
      const WireEdge& w = boundary[e];
      for (size_t k = 0; k + 1 < w.nodes.points.size(); ++k) {
        const gp_Pnt2d p = w.pcurve->Value(w.nodes.params[k]), q = w.pcurve->Value(w.nodes.params[k + 1]);
        segments.push_back({e, k, p, q, std::min(p.X(), q.X()), std::max(p.X(), q.X())});
      }
    }
    std::sort(segments.begin(), segments.end(), [](const Segment& x, const Segment& y) { return x.u0 < y.u0; });
    const auto length = [&](const Segment& s) {
      const EdgeNodes& n = boundary[s.edge].nodes;
      return n.points[s.k].Distance(n.points[s.k + 1]);
    };
    // Per edge, the segments to split this round.
    std::vector<std::vector<char>> split(boundary.size());
    bool any = false;
    for (size_t i = 0; i < segments.size(); ++i) {
      const Segment& x = segments[i];
      for (size_t j = i + 1; j < segments.size() && segments[j].u0 <= x.u1; ++j) {
        const Segment& y = segments[j];
        if (!cross(x.a, x.b, y.a, y.b)) continue;
        const Segment* longer = length(x) >= length(y) ? &x : &y;
        const Segment* shorter = longer == &x ? &y : &x;
        if (!splittable[longer->edge]) longer = shorter;
        if (!splittable[longer->edge]) continue;
        std::vector<char>& marks = split[longer->edge];
        marks.resize(boundary[longer->edge].nodes.points.size(), 0);
        marks[longer->k] = 1;
        any = true;
      }
    }
    if (!any) break;
    for (size_t e = 0; e < boundary.size(); ++e) {
      if (split[e].empty()) continue;
      EdgeNodes& nodes = boundary[e].nodes;
      BRepAdaptor_Curve curve(boundary[e].edge);
      EdgeNodes out;
      for (size_t k = 0; k < nodes.points.size(); ++k) {
        out.points.push_back(nodes.points[k]);
        out.params.push_back(nodes.params[k]);
        if (k < split[e].size() && split[e][k]) {
          const double t = (nodes.params[k] + nodes.params[k + 1]) / 2.0;
          out.points.push_back(curve.Value(t).Transformed(to_face));
          out.params.push_back(t);
          ++added;
        }
      }
      nodes = std::move(out);
    }
  }
}

// `untangle_crossings`: split crossing segments first (for a face to triangulate, not one to
// measure as collapsed, whose boundary runs back along itself by nature).
Boundary boundary_of(const TopoDS_Face& face, uint32_t face_index,
                     const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces,
                     const TopTools_IndexedMapOfShape& edges, double deflection, double angle, double max_edge,
                     const gp_Trsf& to_face, bool untangle_crossings) {
  Boundary out;
  // Every wire's edges with their nodes first, as the wires run...
  std::vector<WireEdge> walked;
  std::vector<size_t> wire_ends;
  for (TopExp_Explorer wires(face, TopAbs_WIRE); wires.More(); wires.Next()) {
    const TopoDS_Wire wire = TopoDS::Wire(wires.Current());
    for (BRepTools_WireExplorer walk(wire, face); walk.More(); walk.Next()) {
      const TopoDS_Edge& edge = walk.Current();  // oriented as the wire runs
      double f, l;
      Handle(Geom2d_Curve) pcurve = BRep_Tool::CurveOnSurface(edge, face, f, l);
      if (pcurve.IsNull()) {
        out.failure = "an edge has no curve on the face";
        return out;
      }
      EdgeNodes nodes = edge_nodes(edge, face, to_face, edge_faces, deflection, angle);
      split_longer_than(nodes, edge, to_face, max_edge);
      if (nodes.points.size() < 2) {
        out.failure = "an edge could not be discretized";
        return out;
      }
      walked.push_back({edge, std::move(pcurve), std::move(nodes)});
    }
    wire_ends.push_back(walked.size());
  }
  // ...crossings undone where asked...
  if (untangle_crossings) untangle(walked, face, to_face);
  // ...then the loops, each edge's nodes in the wire's direction, a shared vertex once.
  const double closing = std::max(BRep_Tool::MaxTolerance(face, TopAbs_VERTEX), Precision::Confusion());
  std::vector<gp_Pnt>& points = out.points;
  std::vector<double>& uv = out.uv;
  size_t wire_start = 0;
  for (const size_t wire_end : wire_ends) {
    const size_t start = points.size();
    const size_t first_edge = out.edges.size();
    for (size_t w = wire_start; w < wire_end; ++w) {
      const TopoDS_Edge& edge = walked[w].edge;
      const EdgeNodes& nodes = walked[w].nodes;
      const size_t n = nodes.points.size();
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
        const gp_Pnt2d q = walked[w].pcurve->Value(nodes.params[k]);
        index[k] = static_cast<uint32_t>(points.size());
        points.push_back(nodes.points[k]);
        uv.push_back(q.X());
        uv.push_back(q.Y());
      }
      for (uint32_t i : index) reported.nodes.push_back(i);
      out.edges.push_back(std::move(reported));
    }
    wire_start = wire_end;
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
    out.loop_ends.push_back(static_cast<uint32_t>(points.size()));
    out.open.push_back(points.size() > start + 1 && points.back().Distance(points[start]) > closing);
  }
  return out;
}

// Where two edges' discretizations crossed, spade split both at the crossing: that point is a
// node of this face on both edges, which the neighbours lack. It goes into the edges' node
// lists here (between the two nodes of the segment it lies on, in (u, v)), so the engine can
// give the neighbours the same node (`cadmesh_geometry::conform`) and the weld has no
// T-junction there.
void add_crossings_to_edges(const std::vector<double>& uv, size_t boundary, std::vector<XEdgeNodes>& edges) {
  const size_t count = uv.size() / 2;
  for (size_t k = boundary; k < count; ++k) {
    const double x = uv[2 * k], y = uv[2 * k + 1];
    for (XEdgeNodes& e : edges) {
      for (size_t s = 0; s + 1 < e.nodes.size(); ++s) {
        const uint32_t a = e.nodes[s], b = e.nodes[s + 1];
        const double dx = uv[2 * b] - uv[2 * a], dy = uv[2 * b + 1] - uv[2 * a + 1];
        const double px = x - uv[2 * a], py = y - uv[2 * a + 1];
        const double length2 = dx * dx + dy * dy;
        const double along = px * dx + py * dy;
        if (!(length2 > 0.0) || along <= 0.0 || along >= length2) continue;
        if (std::abs(px * dy - py * dx) > 1e-9 * length2) continue;
        rust::Vec<uint32_t> with;
        with.reserve(e.nodes.size() + 1);
        for (size_t i = 0; i < e.nodes.size(); ++i) {
          with.push_back(e.nodes[i]);
          if (i == s) with.push_back(static_cast<uint32_t>(k));
        }
        e.nodes = std::move(with);
        break;
      }
    }
  }
}

}  // namespace

FilledFace fill_face(const TopoDS_Face& face, uint32_t face_index,
                     const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces,
                     const TopTools_IndexedMapOfShape& edges, double deflection, double angle, double max_edge,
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

  Boundary loops = boundary_of(face, face_index, edge_faces, edges, deflection, angle, max_edge, to_face, true);
  if (!loops.failure.empty()) {
    out.failure = loops.failure;
    return out;
  }
  std::vector<gp_Pnt>& points = loops.points;
  std::vector<double>& uv = loops.uv;
  const std::vector<uint32_t>& loop_ends = loops.loop_ends;
  out.edges = std::move(loops.edges);
  for (size_t k = 0; k < loop_ends.size(); ++k) {
    if (loop_ends[k] < (k == 0 ? 0 : loop_ends[k - 1]) + 3) {
      out.failure = "a boundary loop has fewer than three nodes";
      return out;
    }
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
  // A plane's triangles need no inside points, flat, they are exact whatever their shape —
  // unless their edges are bounded.
  const bool plane = BRepAdaptor_Surface(face, Standard_False).GetType() == GeomAbs_Plane;
  const bool refine = !plane || max_edge > 0.0;
  // spade's refinement bound on area, in the metric-scaled (u, v): an equilateral triangle of
  // the largest edge.
  const double max_area = max_edge > 0.0 ? std::sqrt(3.0) / 4.0 * max_edge * max_edge : 0.0;
  std::vector<double> scaled(uv.size());
  for (size_t k = 0; k < uv.size(); k += 2) {
    scaled[k] = uv[k] * su;
    scaled[k + 1] = uv[k + 1] * sv;
  }

  const size_t max_points = std::max<size_t>(max_triangles / 2, points.size() + 16);
  const size_t boundary = points.size();
  // A triangle with two corners at one point in space — on a pole (a degenerated edge: one
  // point in space, a line in (u, v)), or at two nodes of a loop that meet — is a segment once
  // welded; it is left out, and its neighbours meet across it.
  std::vector<char> on_pole(boundary, 0);
  for (const XEdgeNodes& e : out.edges) {
    if (!e.degenerated) continue;
    for (uint32_t i : e.nodes) on_pole[i] = 1;
  }
  const auto same_point = [&](uint32_t i, uint32_t j) {
    return (i < boundary && j < boundary && on_pole[i] && on_pole[j]) ||
           points[i].Distance(points[j]) <= Precision::Confusion();
  };
  const auto collapsed = [&](uint32_t a, uint32_t b, uint32_t c) {
    return same_point(a, b) || same_point(b, c) || same_point(c, a);
  };
  // Whether boundary nodes `p` and `q` are neighbours along their loop.
  const auto along_a_loop = [&](uint32_t p, uint32_t q) {
    if (p > q) std::swap(p, q);
    uint32_t start = 0;
    for (uint32_t end : loop_ends) {
      if (q < end) return p >= start && (q == p + 1 || (p == start && q == end - 1));
      start = end;
    }
    return false;
  };
  XUvTriangulation cdt;
  for (int round = 0;; ++round) {
    const uint32_t room = static_cast<uint32_t>(max_points - std::min(max_points, scaled.size() / 2));
    try {
      cdt = triangulate_uv(rust::Slice<const double>(scaled.data(), scaled.size()),
                           rust::Slice<const uint32_t>(loop_ends.data(), loop_ends.size()),
                           round == 0 && refine ? kQualityAngleDeg : 0.0, round == 0 ? max_area : 0.0, room);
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
    // A plane's triangles are exact: rounds would only add points at slivers whose normal
    // rounding turns over.
    if (!refine || round + 1 == kRounds || triangles >= max_triangles || points.size() >= max_points) break;
    std::vector<double> added;
    for (size_t t = 0; t < triangles; ++t) {
      const uint32_t a = cdt.triangles[3 * t], b = cdt.triangles[3 * t + 1], c = cdt.triangles[3 * t + 2];
      if (collapsed(a, b, c)) continue;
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
        continue;
      }
      if (max_edge > 0.0) {
        // An edge still too long: its middle is added (a boundary segment never is: the edge
        // nodes are already closer).
        const uint32_t corner[3] = {a, b, c};
        int longest = -1;
        double length = max_edge;
        for (int k = 0; k < 3; ++k) {
          const double d = points[corner[k]].Distance(points[corner[(k + 1) % 3]]);
          if (d > length) {
            length = d;
            longest = k;
          }
        }
        if (longest >= 0) {
          const uint32_t p = corner[longest], q = corner[(longest + 1) % 3];
          const bool boundary_segment = p < boundary && q < boundary && along_a_loop(p, q);
          if (!boundary_segment) {
            added.push_back((uv[2 * p] + uv[2 * q]) / 2.0 * su);
            added.push_back((uv[2 * p + 1] + uv[2 * q + 1]) / 2.0 * sv);
          }
        }
      }
    }
    if (added.empty()) break;
    scaled.assign(cdt.points.begin(), cdt.points.end());
    scaled.insert(scaled.end(), added.begin(), added.end());
  }

  std::vector<uint32_t> kept;
  kept.reserve(cdt.triangles.size());
  for (size_t t = 0; t + 2 < cdt.triangles.size(); t += 3) {
    const uint32_t a = cdt.triangles[t], b = cdt.triangles[t + 1], c = cdt.triangles[t + 2];
    if (collapsed(a, b, c)) continue;
    kept.insert(kept.end(), {a, b, c});
  }
  const int nodes = static_cast<int>(points.size());
  const int triangles = static_cast<int>(kept.size() / 3);
  if (triangles == 0) {
    out.failure = "no triangle lies inside its boundary";
    return out;
  }
  add_crossings_to_edges(uv, boundary, out.edges);
  Handle(Poly_Triangulation) tri = new Poly_Triangulation(nodes, triangles, Standard_True);
  for (int i = 0; i < nodes; ++i) {
    tri->SetNode(i + 1, points[i]);
    tri->SetUVNode(i + 1, gp_Pnt2d(uv[2 * i], uv[2 * i + 1]));
  }
  for (int t = 0; t < triangles; ++t) {
    // Counter-clockwise in (u, v): along du x dv, the surface's own orientation, as BRepMesh's.
    tri->SetTriangle(t + 1, Poly_Triangle(static_cast<int>(kept[3 * t]) + 1, static_cast<int>(kept[3 * t + 1]) + 1,
                                          static_cast<int>(kept[3 * t + 2]) + 1));
  }
  out.tri = tri;
  return out;
}

namespace {

// Distance from `p` to the segment (a, b).
double to_segment(const gp_Pnt& p, const gp_Pnt& a, const gp_Pnt& b) {
  const gp_Vec ab(a, b);
  const double length2 = ab.SquareMagnitude();
  if (length2 < 1e-300) return p.Distance(a);
  const double t = std::clamp(gp_Vec(a, p).Dot(ab) / length2, 0.0, 1.0);
  return p.Distance(a.Translated(t * ab));
}

// Calls `segment(a, b)` for each segment between two nodes of the loops that is an edge of a
// mesh (not the gap of an open wire).
template <class F>
void for_each_segment(const Boundary& boundary, F segment) {
  uint32_t start = 0;
  for (size_t loop = 0; loop < boundary.loop_ends.size(); ++loop) {
    const uint32_t end = boundary.loop_ends[loop];
    for (uint32_t k = start; k < end; ++k) {
      if (k + 1 == end && boundary.open[loop]) break;
      segment(boundary.points[k], boundary.points[k + 1 < end ? k + 1 : start]);
    }
    start = end;
  }
}

// Whether every closed loop runs back along itself: each of its segments (by the positions of
// its nodes) is walked an even number of times, so it encloses nothing and the neighbours'
// meshes meet across it. An open loop encloses nothing in any mesh: the file's gap is the
// mesh's.
bool encloses_nothing(const Boundary& boundary) {
  using Key = std::array<long long, 3>;
  const auto key = [](const gp_Pnt& p) {
    const double q = Precision::Confusion();
    return Key{std::llround(p.X() / q), std::llround(p.Y() / q), std::llround(p.Z() / q)};
  };
  std::map<std::pair<Key, Key>, int> walked;
  uint32_t start = 0;
  for (size_t loop = 0; loop < boundary.loop_ends.size(); ++loop) {
    const uint32_t end = boundary.loop_ends[loop];
    for (uint32_t k = start; k < end && !boundary.open[loop]; ++k) {
      Key a = key(boundary.points[k]), b = key(boundary.points[k + 1 < end ? k + 1 : start]);
      if (a == b) continue;
      if (b < a) std::swap(a, b);
      walked[{a, b}] += 1;
    }
    start = end;
  }
  return std::all_of(walked.begin(), walked.end(), [](const auto& w) { return w.second % 2 == 0; });
}

// Samples per side of the (u, v) grid a collapsed face is measured on, and per edge.
constexpr int kCollapsedGrid = 33;
constexpr int kCollapsedEdgeSamples = 17;

}  // namespace

double collapsed_face_error(const TopoDS_Face& face, const TopTools_IndexedDataMapOfShapeListOfShape& edge_faces,
                            const TopTools_IndexedMapOfShape& edges, double deflection, double angle) {
  TopLoc_Location surface_loc;
  const Handle(Geom_Surface) surface = BRep_Tool::Surface(face, surface_loc);
  if (surface.IsNull()) return -1.0;
  const gp_Trsf to_face = surface_loc.Transformation().Inverted();
  const Boundary boundary = boundary_of(face, 0, edge_faces, edges, deflection, angle, 0.0, to_face, false);
  if (!boundary.failure.empty() || boundary.loop_ends.empty() || !encloses_nothing(boundary)) return -1.0;
  const auto distance = [&](const gp_Pnt& p) {
    double nearest = std::numeric_limits<double>::infinity();
    for_each_segment(boundary, [&](const gp_Pnt& a, const gp_Pnt& b) { nearest = std::min(nearest, to_segment(p, a, b)); });
    return nearest;
  };
  // The face's inside, on a grid over its (u, v) box...
  double u0, u1, v0, v1;
  BRepTools::UVBounds(face, u0, u1, v0, v1);
  BRepTopAdaptor_FClass2d inside(face, Precision::PConfusion());
  double worst = 0.0;
  int found = 0;
  for (int i = 0; i < kCollapsedGrid; ++i) {
    for (int j = 0; j < kCollapsedGrid; ++j) {
      const double u = u0 + (u1 - u0) * (i + 0.5) / kCollapsedGrid;
      const double v = v0 + (v1 - v0) * (j + 0.5) / kCollapsedGrid;
      if (inside.Perform(gp_Pnt2d(u, v)) != TopAbs_IN) continue;
      worst = std::max(worst, distance(surface->Value(u, v)));
      ++found;
    }
  }
  // ...with nothing inside to measure, no claim is made.
  if (found == 0) return -1.0;
  // ...and its exact edges.
  for (TopExp_Explorer ex(face, TopAbs_EDGE); ex.More(); ex.Next()) {
    const TopoDS_Edge edge = TopoDS::Edge(ex.Current());
    if (BRep_Tool::Degenerated(edge)) continue;
    BRepAdaptor_Curve curve(edge);
    for (int k = 0; k < kCollapsedEdgeSamples; ++k) {
      const double t = curve.FirstParameter() + (curve.LastParameter() - curve.FirstParameter()) * k /
                                                    (kCollapsedEdgeSamples - 1);
      worst = std::max(worst, distance(curve.Value(t).Transformed(to_face)));
    }
  }
  return worst;
}

}  // namespace cadmesh

