#include "wire_repair.hpp"

#include <BRepAdaptor_Curve2d.hxx>
#include <BRepAdaptor_Surface.hxx>
#include <BRepTools_WireExplorer.hxx>
#include <BRep_Builder.hxx>
#include <BRep_Tool.hxx>
#include <Geom2d_Curve.hxx>
#include <ShapeAnalysis_WireOrder.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Edge.hxx>
#include <TopoDS_Face.hxx>
#include <TopoDS_Wire.hxx>
#include <gp_Vec2d.hxx>
#include <gp_XY.hxx>

#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>

namespace cadmesh {
namespace {

// An edge of a wire as the face traverses it: its pcurve's start, end and middle in (u, v).
struct Use {
  TopoDS_Edge edge;
  gp_Pnt2d start, end, middle;
};

Use use_of(const TopoDS_Edge& edge, const TopoDS_Face& face) {
  BRepAdaptor_Curve2d curve(edge, face);
  double a = curve.FirstParameter(), b = curve.LastParameter();
  if (edge.Orientation() == TopAbs_REVERSED) std::swap(a, b);
  return {edge, curve.Value(a), curve.Value(b), curve.Value(0.5 * (a + b))};
}

// A degenerated edge whose pcurve spans more than a turn of u at a v where the surface is no
// pole (two points half a turn apart are distinct): no real boundary does that.
bool is_bogus(const Use& use, const BRepAdaptor_Surface& surface, double period) {
  if (!BRep_Tool::Degenerated(use.edge)) return false;
  if (std::abs(use.end.X() - use.start.X()) <= period * 1.01) return false;
  const double v = use.start.Y();
  const double apart = surface.Value(use.start.X(), v).Distance(surface.Value(use.start.X() + 0.5 * period, v));
  return apart > 100.0 * BRep_Tool::Tolerance(use.edge);
}

// The cheap test every face of every part meets first: only a face with a degenerated edge can
// hold a bogus one, and most faces have none.
bool has_degenerated_edge(const TopoDS_Face& face) {
  for (TopExp_Explorer e(face, TopAbs_EDGE); e.More(); e.Next()) {
    if (BRep_Tool::Degenerated(TopoDS::Edge(e.Current()))) return true;
  }
  return false;
}

bool is_constant_u(const Use& use, double period) {
  return std::abs(use.start.X() - use.end.X()) < 1e-9 * period && std::abs(use.start.Y() - use.end.Y()) > 0.0;
}

// The signed area of the loop the edges make in (u, v), each pcurve moved by its shift along
// u, from 16 pieces of each.
double signed_area(const std::vector<std::pair<TopoDS_Edge, double>>& loop, const TopoDS_Face& face) {
  std::vector<gp_Pnt2d> points;
  for (const auto& [edge, shift] : loop) {
    BRepAdaptor_Curve2d curve(edge, face);
    const double a = curve.FirstParameter(), b = curve.LastParameter();
    const bool backwards = edge.Orientation() == TopAbs_REVERSED;
    for (int k = 0; k < 16; ++k) {
      const double t = backwards ? b - (b - a) * k / 16.0 : a + (b - a) * k / 16.0;
      const gp_Pnt2d p = curve.Value(t);
      points.emplace_back(p.X() + shift, p.Y());
    }
  }
  double twice = 0.0;
  for (size_t i = 0; i < points.size(); ++i) {
    const gp_Pnt2d& p = points[i];
    const gp_Pnt2d& q = points[(i + 1) % points.size()];
    twice += p.X() * q.Y() - q.X() * p.Y();
  }
  return 0.5 * twice;
}

// The wire rebuilt, or nothing when it has no bogus edge or cannot be made one loop.
std::optional<TopoDS_Wire> repaired_wire(const TopoDS_Wire& wire, const TopoDS_Face& face,
                                         const BRepAdaptor_Surface& surface, double period) {
  std::vector<Use> uses;
  bool bogus = false;
  for (BRepTools_WireExplorer it(wire, face); it.More(); it.Next()) {
    Use use = use_of(it.Current(), face);
    if (is_bogus(use, surface, period)) {
      bogus = true;
    } else {
      uses.push_back(use);
    }
  }
  if (!bogus || uses.size() < 2) return std::nullopt;

  // The face's seam: two edges along u = constant one period apart (the same meridian twice).
  // Every other edge is brought between them.
  std::optional<double> seam;
  std::vector<bool> high_seam(uses.size(), false);
  for (size_t i = 0; i < uses.size(); ++i) {
    if (!is_constant_u(uses[i], period)) continue;
    for (size_t j = 0; j < uses.size(); ++j) {
      if (i != j && is_constant_u(uses[j], period) &&
          std::abs(uses[j].start.X() - uses[i].start.X() - period) < 1e-6 * period) {
        seam = uses[i].start.X();
        high_seam[j] = true;
      }
    }
  }
  if (!seam) return std::nullopt;
  // An edge closed on the face (a seam used twice) has two pcurves here, and moving one with
  // UpdateEdge would drop the other: such wires are left as they are.
  for (const Use& use : uses) {
    if (BRep_Tool::IsClosed(use.edge, face)) return std::nullopt;
  }
  const double u0 = *seam;
  std::vector<double> shift(uses.size());
  for (size_t i = 0; i < uses.size(); ++i) {
    if (high_seam[i]) {
      shift[i] = u0 + period - uses[i].start.X();
    } else if (is_constant_u(uses[i], period) &&
               std::abs(std::remainder(uses[i].start.X() - u0, period)) < 1e-9 * period) {
      shift[i] = u0 - uses[i].start.X();  // the low seam
    } else {
      shift[i] = -std::floor((uses[i].middle.X() - u0) / period + 1e-9) * period;
    }
  }

  // Chain the shifted pcurves end to start, turning edges that ran backwards.
  ShapeAnalysis_WireOrder order(Standard_False, 1e-6 * period);
  for (size_t i = 0; i < uses.size(); ++i) {
    order.Add(gp_XY(uses[i].start.X() + shift[i], uses[i].start.Y()), gp_XY(uses[i].end.X() + shift[i], uses[i].end.Y()));
  }
  order.Perform();
  // 0, 1, 3: in order or reordered; -1: some edges turned, no gap. Anything else leaves gaps.
  const int status = order.Status();
  if (!order.IsDone() || status < -1 || status == 2) return std::nullopt;
  if (order.NbEdges() != static_cast<int>(uses.size())) return std::nullopt;

  std::vector<std::pair<TopoDS_Edge, double>> loop;
  for (int n = 1; n <= order.NbEdges(); ++n) {
    const int k = order.Ordered(n);
    const size_t i = static_cast<size_t>(std::abs(k) - 1);
    loop.emplace_back(k > 0 ? uses[i].edge : TopoDS::Edge(uses[i].edge.Reversed()), shift[i]);
  }
  // The repaired loop bounds the face: counter-clockwise in (u, v) of the forward face.
  const double area = signed_area(loop, face);
  const double width = surface.LastVParameter() - surface.FirstVParameter();
  if (!(std::abs(area) > 1e-9 * period * std::abs(width))) return std::nullopt;
  if (area < 0.0) {
    std::reverse(loop.begin(), loop.end());
    for (auto& entry : loop) entry.first = TopoDS::Edge(entry.first.Reversed());
  }
  // Only now are the edges changed: each pcurve on this face moved into the period (the edges
  // stay shared with the neighbours, whose pcurves are on their own surfaces).
  BRep_Builder builder;
  for (size_t i = 0; i < uses.size(); ++i) {
    if (shift[i] == 0.0) continue;
    double first = 0.0, last = 0.0;
    Handle(Geom2d_Curve) pcurve = BRep_Tool::CurveOnSurface(uses[i].edge, face, first, last);
    if (pcurve.IsNull()) continue;
    Handle(Geom2d_Curve) moved = Handle(Geom2d_Curve)::DownCast(pcurve->Translated(gp_Vec2d(shift[i], 0.0)));
    builder.UpdateEdge(uses[i].edge, moved, face, BRep_Tool::Tolerance(uses[i].edge));
  }
  TopoDS_Wire fixed;
  builder.MakeWire(fixed);
  for (const auto& entry : loop) builder.Add(fixed, entry.first);
  fixed.Closed(Standard_True);
  return fixed;
}

}  // namespace

TopoDS_Shape repair_doubled_wires(const TopoDS_Shape& shape, const Handle(BRepTools_ReShape)& history,
                                  int& repaired) {
  repaired = 0;
  BRep_Builder builder;
  // Each face once, however often the part uses it: a repair changes the edges' pcurves.
  TopTools_IndexedMapOfShape faces;
  TopExp::MapShapes(shape, TopAbs_FACE, faces);
  for (int f = 1; f <= faces.Extent(); ++f) {
    const TopoDS_Face& face = TopoDS::Face(faces(f));
    if (!has_degenerated_edge(face) || BRep_Tool::Surface(face).IsNull()) continue;
    const TopoDS_Face forward = TopoDS::Face(face.Oriented(TopAbs_FORWARD));
    const BRepAdaptor_Surface surface(forward, Standard_False);
    if (!surface.IsUPeriodic()) continue;
    const double period = surface.UPeriod();
    TopoDS_Face rebuilt = TopoDS::Face(forward.EmptyCopied());
    bool changed = false;
    for (TopExp_Explorer w(forward, TopAbs_WIRE); w.More(); w.Next()) {
      const TopoDS_Wire& wire = TopoDS::Wire(w.Current());
      if (std::optional<TopoDS_Wire> fixed = repaired_wire(wire, forward, surface, period)) {
        builder.Add(rebuilt, *fixed);
        changed = true;
      } else {
        builder.Add(rebuilt, wire);
      }
    }
    if (!changed) continue;
    history->Replace(face, rebuilt.Oriented(face.Orientation()));
    ++repaired;
  }
  return repaired ? history->Apply(shape) : shape;
}

}  // namespace cadmesh
