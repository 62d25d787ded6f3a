// Why split edges rather than triangulate the face again: a new triangulation (fill.cpp's, from
// the boundary nodes) is Delaunay in a (u, v) metric taken at one point, which next to a pole
// makes slivers standing across the surface; splitting BRepMesh's own triangles keeps its
// shapes, which already follow the surface, and only adds nodes where the error is.
//
// The worst triangle first: its longest inside edge is split at its middle in (u, v) — both
// triangles beside the edge are halved, so the mesh stays conforming — or, when its long edges
// are all on the face's boundary, a node goes at its centre. Poles: a node on a degenerate
// edge has an arbitrary coordinate along it (BRepMesh puts one node there), so wherever such a
// node is mixed into a (u, v), that coordinate is taken from the other corners instead: the
// middle of an edge from a sphere's pole lies on its meridian.
#include "subdivide.hpp"

#include <BRepAdaptor_Surface.hxx>
#include <BRep_Tool.hxx>
#include <Extrema_GenLocateExtPS.hxx>
#include <Extrema_POnSurf.hxx>
#include <Geom2d_Curve.hxx>
#include <Poly_PolygonOnTriangulation.hxx>
#include <TopExp_Explorer.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Edge.hxx>
#include <gp_Vec.hxx>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <queue>
#include <unordered_map>
#include <unordered_set>
#include <vector>

namespace cadmesh {

namespace {

constexpr double kPi = 3.14159265358979323846;

// The samples `measure_face` takes: the centre, the edge midpoints, halfway to each corner.
constexpr double kSamples[7][3] = {
    {1.0 / 3, 1.0 / 3, 1.0 / 3}, {0.5, 0.5, 0.0},       {0.0, 0.5, 0.5},       {0.5, 0.0, 0.5},
    {2.0 / 3, 1.0 / 6, 1.0 / 6}, {1.0 / 6, 2.0 / 3, 1.0 / 6}, {1.0 / 6, 1.0 / 6, 2.0 / 3},
};

// An inside edge is split only when it is at least this share of its triangle's longest edge;
// else the triangle gets a node at its centre (splitting a short edge would leave a sliver).
constexpr double kSplitShare = 0.6;

uint64_t edge_key(int a, int b) {
  const auto lo = static_cast<uint64_t>(std::min(a, b));
  const auto hi = static_cast<uint64_t>(std::max(a, b));
  return (hi << 32) | lo;
}

class Subdivision {
 public:
  Subdivision(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri, const TopLoc_Location& loc,
              double tolerance, double angle_deg)
      : surface_(face, Standard_True), search_(surface_), tolerance_(tolerance), angle_deg_(angle_deg) {
    const gp_Trsf trsf = loc.Transformation();
    for (int i = 1; i <= tri->NbNodes(); ++i) {
      points_.push_back(tri->Node(i).Transformed(trsf));
      uvs_.push_back(tri->UVNode(i));
      arbitrary_.push_back(-1);
    }
    for (int t = 1; t <= tri->NbTriangles(); ++t) {
      int a, b, c;
      tri->Triangle(t).Get(a, b, c);
      add_triangle({a - 1, b - 1, c - 1});
    }
    // Edges with one triangle are the face's boundary (its edges, both sides of a seam): never
    // split, they are shared with the neighbours' meshes.
    for (const auto& [key, sides] : edges_) {
      if (sides[0] < 0 || sides[1] < 0) boundary_.insert(key);
    }
    mark_poles(face, tri, loc);
  }

  // Splits until every triangle is within the tolerance or `max_triangles` is reached; false
  // when no split was made.
  bool run(size_t max_triangles) {
    using Entry = std::pair<double, int>;
    std::priority_queue<Entry> worst;
    errors_.resize(triangles_.size());
    for (size_t t = 0; t < triangles_.size(); ++t) {
      errors_[t] = error(triangles_[t]);
      if (errors_[t] > tolerance_) worst.push({errors_[t], static_cast<int>(t)});
    }
    bool split_any = false;
    while (!worst.empty() && triangles_.size() < max_triangles) {
      const auto [e, t] = worst.top();
      worst.pop();
      // Stale: the triangle was split since (its error changed).
      if (static_cast<size_t>(t) >= errors_.size() || errors_[t] != e) continue;
      const std::vector<int> made = split(t);
      if (made.empty()) continue;  // nothing could be split: the measurer will report it
      split_any = true;
      errors_.resize(triangles_.size());
      for (int m : made) {
        errors_[m] = error(triangles_[m]);
        if (errors_[m] > tolerance_) worst.push({errors_[m], m});
      }
    }
    return split_any;
  }

  Handle(Poly_Triangulation) result(const Handle(Poly_Triangulation) & tri, const TopLoc_Location& loc) const {
    const int first = tri->NbNodes();
    Handle(Poly_Triangulation) out =
        new Poly_Triangulation(static_cast<int>(points_.size()), static_cast<int>(triangles_.size()), Standard_True);
    const gp_Trsf to_local = loc.Transformation().Inverted();
    for (int i = 0; i < static_cast<int>(points_.size()); ++i) {
      // The first nodes exactly as they were: the weld matches them with the neighbours'.
      out->SetNode(i + 1, i < first ? tri->Node(i + 1) : points_[i].Transformed(to_local));
      out->SetUVNode(i + 1, uvs_[i]);
    }
    for (int t = 0; t < static_cast<int>(triangles_.size()); ++t) {
      const auto& n = triangles_[t];
      out->SetTriangle(t + 1, Poly_Triangle(n[0] + 1, n[1] + 1, n[2] + 1));
    }
    out->Deflection(tolerance_);
    return out;
  }

 private:
  using Triangle = std::array<int, 3>;

  void add_triangle(const Triangle& n) {
    const int t = static_cast<int>(triangles_.size());
    triangles_.push_back(n);
    link(t);
  }

  void link(int t) {
    const Triangle& n = triangles_[t];
    for (int k = 0; k < 3; ++k) {
      auto [it, fresh] = edges_.try_emplace(edge_key(n[k], n[(k + 1) % 3]), std::array<int, 2>{-1, -1});
      auto& sides = it->second;
      // A third triangle on one edge (a non-manifold input) makes it a boundary: not split.
      if (sides[0] < 0) {
        sides[0] = t;
      } else if (sides[1] < 0) {
        sides[1] = t;
      } else {
        boundary_.insert(it->first);
      }
    }
  }

  void unlink(int t) {
    const Triangle& n = triangles_[t];
    for (int k = 0; k < 3; ++k) {
      auto it = edges_.find(edge_key(n[k], n[(k + 1) % 3]));
      if (it == edges_.end()) continue;
      for (int& side : it->second) {
        if (side == t) side = -1;
      }
      if (it->second[0] < 0 && it->second[1] < 0) edges_.erase(it);
    }
  }

  // Nodes on a degenerate edge, with the (u, v) coordinate that is arbitrary there: the one the
  // edge's curve on the face runs along.
  void mark_poles(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri, const TopLoc_Location& loc) {
    for (TopExp_Explorer ex(face, TopAbs_EDGE); ex.More(); ex.Next()) {
      const TopoDS_Edge edge = TopoDS::Edge(ex.Current());
      if (!BRep_Tool::Degenerated(edge)) continue;
      double f, l;
      const Handle(Geom2d_Curve) pcurve = BRep_Tool::CurveOnSurface(edge, face, f, l);
      if (pcurve.IsNull()) continue;
      const gp_Pnt2d a = pcurve->Value(f), b = pcurve->Value(l);
      const int along = std::abs(b.X() - a.X()) >= std::abs(b.Y() - a.Y()) ? 0 : 1;
      TopLoc_Location tri_loc = loc;
      const Handle(Poly_PolygonOnTriangulation) & poly = BRep_Tool::PolygonOnTriangulation(edge, tri, tri_loc);
      if (poly.IsNull()) continue;
      for (int k = 1; k <= poly->NbNodes(); ++k) arbitrary_[poly->Node(k) - 1] = along;
    }
  }

  // The (u, v) of the barycentric mix `w` of `n`'s corners, a pole's arbitrary coordinate taken
  // from the other corners.
  gp_Pnt2d mix_uv(const int* n, const double* w, int corners) const {
    double coord[2];
    for (int c = 0; c < 2; ++c) {
      double sum = 0.0, weight = 0.0, plain = 0.0;
      for (int k = 0; k < corners; ++k) {
        const double x = c == 0 ? uvs_[n[k]].X() : uvs_[n[k]].Y();
        plain += w[k] * x;
        if (arbitrary_[n[k]] == c || w[k] == 0.0) continue;
        sum += w[k] * x;
        weight += w[k];
      }
      coord[c] = weight > 0.0 ? sum / weight : plain;
    }
    return {coord[0], coord[1]};
  }

  gp_Pnt mix_point(const int* n, const double* w, int corners) const {
    gp_XYZ sum(0, 0, 0);
    for (int k = 0; k < corners; ++k) sum += w[k] * points_[n[k]].XYZ();
    return gp_Pnt(sum);
  }

  // The triangle's largest estimated distance to the surface over its samples.
  double error(const Triangle& n) {
    double worst = 0.0;
    for (const auto& w : kSamples) {
      const gp_Pnt q = mix_point(n.data(), w, 3);
      const gp_Pnt2d uv = mix_uv(n.data(), w, 3);
      double distance = q.Distance(surface_.Value(uv.X(), uv.Y()));
      if (distance > tolerance_) {
        search_.Perform(q, uv.X(), uv.Y(), Standard_True);
        if (search_.IsDone()) distance = std::min(distance, std::sqrt(search_.SquareDistance()));
      }
      worst = std::max(worst, distance);
    }
    return worst;
  }

  // Degrees between the triangle's normal and the surface's at its centre; 180 for a triangle
  // with no area.
  double deviation(const Triangle& n) const {
    const gp_Vec facet = gp_Vec(points_[n[0]], points_[n[1]]).Crossed(gp_Vec(points_[n[0]], points_[n[2]]));
    if (facet.SquareMagnitude() < 1e-30) return 180.0;
    const double third[3] = {1.0 / 3, 1.0 / 3, 1.0 / 3};
    const gp_Pnt2d uv = mix_uv(n.data(), third, 3);
    gp_Pnt at;
    gp_Vec du, dv;
    surface_.D1(uv.X(), uv.Y(), at, du, dv);
    const gp_Vec normal = du.Crossed(dv);
    if (normal.SquareMagnitude() < 1e-30) return 0.0;  // an apex: nothing to compare
    return std::acos(std::clamp(facet.Normalized().Dot(normal.Normalized()), -1.0, 1.0)) * 180.0 / kPi;
  }

  int add_node(const gp_Pnt2d& uv, int arbitrary) {
    points_.push_back(surface_.Value(uv.X(), uv.Y()));
    uvs_.push_back(uv);
    arbitrary_.push_back(arbitrary);
    return static_cast<int>(points_.size()) - 1;
  }

  void drop_last_node() {
    points_.pop_back();
    uvs_.pop_back();
    arbitrary_.pop_back();
  }

  double length(int a, int b) const { return points_[a].Distance(points_[b]); }

  // Splits triangle `t` (an edge or its centre) and returns the triangles made or changed;
  // empty when every way of splitting it was refused.
  std::vector<int> split(int t) {
    const Triangle n = triangles_[t];
    // Its edges, longest first.
    std::array<int, 3> order = {0, 1, 2};
    std::sort(order.begin(), order.end(), [&](int x, int y) {
      return length(n[x], n[(x + 1) % 3]) > length(n[y], n[(y + 1) % 3]);
    });
    const double longest = length(n[order[0]], n[(order[0] + 1) % 3]);
    for (int k : order) {
      const int a = n[k], b = n[(k + 1) % 3];
      if (length(a, b) < kSplitShare * longest) break;
      if (boundary_.count(edge_key(a, b)) != 0) continue;
      std::vector<int> made = split_edge(a, b);
      if (!made.empty()) return made;
    }
    return split_centre(t);
  }

  // Both triangles beside the inside edge (a, b) halved at its middle.
  std::vector<int> split_edge(int a, int b) {
    const uint64_t key = edge_key(a, b);
    const auto it = edges_.find(key);
    if (it == edges_.end() || it->second[0] < 0 || it->second[1] < 0) return {};
    const std::array<int, 2> sides = it->second;
    const int ends[2] = {a, b};
    const double half[2] = {0.5, 0.5};
    // The middle of an edge from a pole runs along the pole's arbitrary coordinate too.
    const int arbitrary = arbitrary_[a] >= 0 && arbitrary_[a] == arbitrary_[b] ? arbitrary_[a] : -1;
    const int m = add_node(mix_uv(ends, half, 2), arbitrary);
    std::vector<Triangle> replaced, made;
    double before = 0.0;
    for (int side : sides) {
      const Triangle& n = triangles_[side];
      replaced.push_back(n);
      before = std::max(before, deviation(n));
      // The triangle's corners rotated so its edge (a, b) comes first, in its own winding.
      int k = 0;
      while (!((n[k] == a && n[(k + 1) % 3] == b) || (n[k] == b && n[(k + 1) % 3] == a))) ++k;
      const int p = n[k], q = n[(k + 1) % 3], r = n[(k + 2) % 3];
      made.push_back({p, m, r});
      made.push_back({m, q, r});
    }
    if (!acceptable(made, before)) {
      drop_last_node();
      boundary_.insert(key);  // not tried again
      return {};
    }
    unlink(sides[0]);
    unlink(sides[1]);
    triangles_[sides[0]] = made[0];
    triangles_[sides[1]] = made[2];
    link(sides[0]);
    link(sides[1]);
    add_triangle(made[1]);
    add_triangle(made[3]);
    const int size = static_cast<int>(triangles_.size());
    return {sides[0], sides[1], size - 2, size - 1};
  }

  // A node at the triangle's centre, three triangles for one.
  std::vector<int> split_centre(int t) {
    const Triangle n = triangles_[t];
    const double third[3] = {1.0 / 3, 1.0 / 3, 1.0 / 3};
    const int g = add_node(mix_uv(n.data(), third, 3), -1);
    const std::vector<Triangle> made = {{n[0], n[1], g}, {n[1], n[2], g}, {n[2], n[0], g}};
    if (!acceptable(made, deviation(n))) {
      drop_last_node();
      return {};
    }
    unlink(t);
    triangles_[t] = made[0];
    link(t);
    add_triangle(made[1]);
    add_triangle(made[2]);
    const int size = static_cast<int>(triangles_.size());
    return {t, size - 2, size - 1};
  }

  bool acceptable(const std::vector<Triangle>& made, double before) const {
    const double limit = std::max(angle_deg_, before);
    return std::all_of(made.begin(), made.end(), [&](const Triangle& n) { return deviation(n) <= limit; });
  }

  BRepAdaptor_Surface surface_;
  Extrema_GenLocateExtPS search_;
  double tolerance_;
  double angle_deg_;
  // Per node, in the part's frame: position, (u, v), and which coordinate is arbitrary there
  // (0 u, 1 v, -1 none).
  std::vector<gp_Pnt> points_;
  std::vector<gp_Pnt2d> uvs_;
  std::vector<int> arbitrary_;
  std::vector<Triangle> triangles_;
  std::vector<double> errors_;
  // Per edge, its one or two triangles (-1 for none).
  std::unordered_map<uint64_t, std::array<int, 2>> edges_;
  // Edges never split: the face's boundary, and those whose split was refused.
  std::unordered_set<uint64_t> boundary_;
};

}  // namespace

Handle(Poly_Triangulation) subdivide_face(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri,
                                          const TopLoc_Location& loc, double tolerance, double angle_deg,
                                          size_t max_triangles) {
  if (BRep_Tool::Surface(face).IsNull() || tri.IsNull() || !tri->HasUVNodes()) return {};
  Subdivision subdivision(face, tri, loc, tolerance, angle_deg);
  if (!subdivision.run(max_triangles)) return {};
  return subdivision.result(tri, loc);
}

}  // namespace cadmesh
