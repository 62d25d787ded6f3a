// One prototype's B-rep → per-face triangulations plus the edge polylines that let the Rust side
// weld faces into one crack-free mesh.
#include "bridge.hpp"
#include "brep.hpp"
#include "fill.hpp"
#include "measure.hpp"
#include "subdivide.hpp"

#include <BRepLib_ToolTriangulatedShape.hxx>
#include <BRepMesh_IncrementalMesh.hxx>
#include <BRepTools.hxx>
#include <BRep_Tool.hxx>
#include <IMeshTools_Parameters.hxx>
#include <Poly_PolygonOnTriangulation.hxx>
#include <Poly_Triangulation.hxx>
#include <BRepAdaptor_Surface.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_IndexedDataMapOfShapeListOfShape.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Edge.hxx>
#include <TopoDS_Face.hxx>

#include <algorithm>
#include <optional>

namespace cadmesh {

namespace {

uint8_t surface_type(const TopoDS_Face& face) {
  if (BRep_Tool::Surface(face).IsNull()) return GeomAbs_OtherSurface;
  BRepAdaptor_Surface surface(face, Standard_False);
  return static_cast<uint8_t>(std::min<int>(surface.GetType(), GeomAbs_OtherSurface));
}

XFaceMesh face_mesh(const TopoDS_Face& face, const Handle(Poly_Triangulation) & tri, const TopLoc_Location& loc) {
  XFaceMesh out;
  out.surface_type = surface_type(face);
  out.reversed = face.Orientation() == TopAbs_REVERSED;
  const gp_Trsf trsf = loc.Transformation();
  const bool has_surface = !BRep_Tool::Surface(face).IsNull();
  if (has_surface && !tri->HasNormals()) BRepLib_ToolTriangulatedShape::ComputeNormals(face, tri);
  const int n = tri->NbNodes();
  out.positions.reserve(3 * n);
  out.normals.reserve(3 * n);
  out.uvs.reserve(2 * n);
  for (int i = 1; i <= n; ++i) {
    const gp_Pnt p = tri->Node(i).Transformed(trsf);
    out.positions.push_back(p.X());
    out.positions.push_back(p.Y());
    out.positions.push_back(p.Z());
    gp_Dir nrm(0, 0, 1);
    if (tri->HasNormals()) {
      gp_Vec v = tri->Normal(i);
      if (v.SquareMagnitude() > 0) nrm = gp_Dir(v).Transformed(trsf);
    }
    // The surface normal points along the surface's own orientation; a reversed face's outside
    // is the other side.
    if (out.reversed) nrm.Reverse();
    out.normals.push_back(static_cast<float>(nrm.X()));
    out.normals.push_back(static_cast<float>(nrm.Y()));
    out.normals.push_back(static_cast<float>(nrm.Z()));
    if (tri->HasUVNodes()) {
      const gp_Pnt2d uv = tri->UVNode(i);
      out.uvs.push_back(uv.X());
      out.uvs.push_back(uv.Y());
    } else {
      out.uvs.push_back(0.0);
      out.uvs.push_back(0.0);
    }
  }
  const bool flip = out.reversed != (trsf.IsNegative() == Standard_True);
  out.triangles.reserve(3 * tri->NbTriangles());
  for (int t = 1; t <= tri->NbTriangles(); ++t) {
    int a, b, c;
    tri->Triangle(t).Get(a, b, c);
    if (flip) std::swap(b, c);
    out.triangles.push_back(static_cast<uint32_t>(a - 1));
    out.triangles.push_back(static_cast<uint32_t>(b - 1));
    out.triangles.push_back(static_cast<uint32_t>(c - 1));
  }
  // A tessellated-only face (no surface) has no normals from OCCT: derive them from triangles.
  if (!has_surface || !tri->HasNormals()) {
    std::vector<double> acc(3 * n, 0.0);
    for (size_t t = 0; t + 2 < out.triangles.size(); t += 3) {
      const uint32_t i0 = out.triangles[t], i1 = out.triangles[t + 1], i2 = out.triangles[t + 2];
      const double* p0 = &out.positions[3 * i0];
      const double* p1 = &out.positions[3 * i1];
      const double* p2 = &out.positions[3 * i2];
      const double e1[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
      const double e2[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
      const double cr[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
      for (uint32_t i : {i0, i1, i2}) {
        for (int k = 0; k < 3; ++k) acc[3 * i + k] += cr[k];
      }
    }
    for (int i = 0; i < n; ++i) {
      const double len = std::sqrt(acc[3 * i] * acc[3 * i] + acc[3 * i + 1] * acc[3 * i + 1] + acc[3 * i + 2] * acc[3 * i + 2]);
      for (int k = 0; k < 3; ++k) out.normals[3 * i + k] = len > 0 ? static_cast<float>(acc[3 * i + k] / len) : 0.0f;
    }
  }
  return out;
}

}  // namespace

std::unique_ptr<XShape> decode_brep(rust::Slice<const uint8_t> brep) {
  return guarded("B-rep decoding", [&]() {
    auto out = std::make_unique<XShape>();
    out->shape = decode_shape(brep);
    return out;
  });
}

static XPartMesh mesh_shape(XShape& decoded, const XMeshParams& params, const ProgressSink& progress);

// Triangles a face BRepMesh left empty may get from the fallback (fill.cpp), at most.
constexpr size_t kFillMaxTriangles = 200000;
// A face made finer alone (subdivide.cpp) may grow to this many times its triangles (plus a
// few, for faces of one or two), at most; a face that needs more is left to a finer chord for
// the whole part (the engine's refine.rs).
constexpr size_t kSubdivideGrowth = 8;
constexpr size_t kSubdivideSlack = 64;
// Subdivision aims this far inside the tolerance: its estimate bounds the measured error from
// above, the margin only absorbs rounding.
constexpr double kSubdivideMargin = 0.99;
constexpr double kPi = 3.14159265358979323846;

XPartMesh tessellate_shape(XShape& decoded, const XMeshParams& params, const ProgressSink& progress) {
  try {
    return mesh_shape(decoded, params, progress);
  } catch (const Stopped&) {
    XPartMesh stopped;
    stopped.failed_faces = 0;
    stopped.filled_faces = 0;
    stopped.collapsed_faces = 0;
    stopped.unfolded_faces = 0;
    stopped.stopped = true;
    return stopped;
  }
}

static XPartMesh mesh_shape(XShape& decoded, const XMeshParams& params, const ProgressSink& progress) {
  return guarded("tessellation", [&]() {
    if (!(params.deflection > 0.0)) throw std::runtime_error("chord tolerance must be positive");
    if (!(params.angle > 0.0)) throw std::runtime_error("angular tolerance must be positive");
    const TopoDS_Shape& shape = decoded.shape;
    // A cached shape keeps the triangulation of its last request, and BRepMesh would keep any
    // finer one: start clean so the result depends on these parameters only. Cleaning after
    // reading the result also keeps cached shapes small.
    BRepTools::Clean(shape);
    struct CleanOnExit {
      const TopoDS_Shape& shape;
      ~CleanOnExit() {
        try {
          BRepTools::Clean(shape);
        } catch (...) {
        }
      }
    } clean_on_exit{shape};

    IMeshTools_Parameters mp;
    mp.Deflection = params.deflection;
    mp.Angle = params.angle;
    mp.Relative = Standard_False;
    mp.MinSize = params.min_size > 0.0 ? params.min_size : Precision::Confusion();
    mp.InParallel = params.parallel ? Standard_True : Standard_False;
    mp.ControlSurfaceDeflection = Standard_True;
    {
      SinkProgress indicator(progress, "mesh");
      BRepMesh_IncrementalMesh mesher(shape, mp, indicator.Start());
      if (indicator.stopped()) throw Stopped{};
    }

    XPartMesh out;
    out.failed_faces = 0;
    out.filled_faces = 0;
    out.collapsed_faces = 0;
    out.unfolded_faces = 0;
    out.stopped = false;
    TopTools_IndexedMapOfShape faces, edges;
    TopExp::MapShapes(shape, TopAbs_FACE, faces);
    TopExp::MapShapes(shape, TopAbs_EDGE, edges);
    // Which faces each edge bounds, for the faces triangulated by fill.cpp (made when first
    // needed).
    TopTools_IndexedDataMapOfShapeListOfShape edge_faces;
    bool edge_faces_made = false;
    const auto fill = [&](const TopoDS_Face& face, int f) {
      if (!edge_faces_made) {
        TopExp::MapShapesAndAncestors(shape, TopAbs_EDGE, TopAbs_FACE, edge_faces);
        edge_faces_made = true;
      }
      FilledFace filled;
      try {
        filled = fill_face(face, static_cast<uint32_t>(f - 1), edge_faces, edges, params.deflection, params.angle,
                           params.max_edge, kFillMaxTriangles);
      } catch (const Standard_Failure& e) {
        filled.failure = failure_message(e);
      }
      return filled;
    };
    const double angle_deg = params.angle * 180.0 / kPi;
    // `measured` and `folded`, when the caller has them, are `tri`'s check and folded triangles
    // (not measured again).
    const auto add_face = [&](const TopoDS_Face& face, const Handle(Poly_Triangulation)& tri,
                              const TopLoc_Location& loc, const FaceCheck* measured = nullptr,
                              int folded = -1) {
      if (!params.measure) {
        out.faces.push_back(face_mesh(face, tri, loc));
        return;
      }
      FaceCheck check = measured ? *measured : measure_face(face, tri, loc, params.deflection);
      Handle(Poly_Triangulation) kept = tri;
      // A face over the tolerance made finer alone; kept only if the measurer finds it nearer
      // the surface with normals no worse than the tolerance or the face's own were, and no
      // more of its triangles fold over.
      if (params.refine_faces && check.chord_error > params.deflection) {
        const size_t n = static_cast<size_t>(tri->NbTriangles());
        const size_t limit = std::min(kSubdivideGrowth * n + kSubdivideSlack, n + kFillMaxTriangles);
        const Handle(Poly_Triangulation) finer =
            subdivide_face(face, tri, loc, kSubdivideMargin * params.deflection, angle_deg, limit);
        if (!finer.IsNull()) {
          const FaceCheck again = measure_face(face, finer, loc, params.deflection);
          if (again.chord_error < check.chord_error &&
              again.normal_deviation_deg <= std::max(angle_deg, check.normal_deviation_deg) &&
              folded_triangles(face, finer, loc) <= (folded >= 0 ? folded : folded_triangles(face, tri, loc))) {
            kept = finer;
            check = again;
          }
        }
      }
      out.faces.push_back(face_mesh(face, kept, loc));
      out.chord_errors.push_back(check.chord_error);
      out.normal_deviations.push_back(check.normal_deviation_deg);
    };
    out.faces.reserve(faces.Extent());
    for (int f = 1; f <= faces.Extent(); ++f) {
      const TopoDS_Face face = TopoDS::Face(faces(f));
      TopLoc_Location loc;
      const Handle(Poly_Triangulation) & tri = BRep_Tool::Triangulation(face, loc);
      const bool meshed = !tri.IsNull() && tri->NbTriangles() > 0;
      // BRepMesh has no largest edge, and puts inside nodes on some planes: with either asked
      // for, fill.cpp triangulates the face again on the same edge nodes (split alike on both
      // sides of an edge for the largest edge), so the weld still joins it to its neighbours.
      // Where it cannot, BRepMesh's triangulation stays.
      const bool again = params.max_edge > 0.0 || (params.planar_minimal && surface_type(face) == GeomAbs_Plane);
      if (!meshed || again) {
        FilledFace filled = fill(face, f);
        if (!filled.tri.IsNull()) {
          add_face(face, filled.tri, filled.loc);
          for (XEdgeNodes& e : filled.edges) out.edges.push_back(std::move(e));
          if (!meshed) out.filled_faces += 1;
          continue;
        }
      }
      if (!meshed) {
        XFaceMesh empty;
        empty.surface_type = surface_type(face);
        empty.reversed = face.Orientation() == TopAbs_REVERSED;
        out.faces.push_back(std::move(empty));
        // A sliver whose boundary nodes meet each other is no opening: within the chord, it
        // needs no triangles.
        double collapsed = -1.0;
        try {
          collapsed = collapsed_face_error(face, edge_faces, edges, params.deflection, params.angle);
        } catch (const Standard_Failure&) {
        }
        if (collapsed >= 0.0 && collapsed <= params.deflection) {
          out.collapsed_faces += 1;
          if (params.measure) {
            out.chord_errors.push_back(collapsed);
            out.normal_deviations.push_back(0.0);
          }
          continue;
        }
        out.failed_faces += 1;
        if (params.measure) {
          // No triangles: the face is a hole, whatever the tolerance.
          out.chord_errors.push_back(-1.0);
          out.normal_deviations.push_back(-1.0);
        }
        continue;
      }
      // BRepMesh's triangles folding over the surface (a flipped one, a sliver with no area):
      // the face triangulated again on its own edge nodes, kept if fewer fold and it keeps
      // within the chord (or no farther than BRepMesh's).
      const int folded = params.measure ? folded_triangles(face, tri, loc) : 0;
      std::optional<FaceCheck> before;
      if (folded > 0) {
        FilledFace filled = fill(face, f);
        const int folded_after = filled.tri.IsNull() ? folded : folded_triangles(face, filled.tri, filled.loc);
        if (folded_after < folded) {
          before = measure_face(face, tri, loc, params.deflection);
          const FaceCheck after = measure_face(face, filled.tri, filled.loc, params.deflection);
          if (after.chord_error <= std::max(params.deflection, before->chord_error)) {
            add_face(face, filled.tri, filled.loc, &after, folded_after);
            for (XEdgeNodes& e : filled.edges) out.edges.push_back(std::move(e));
            out.unfolded_faces += 1;
            continue;
          }
        }
      }
      add_face(face, tri, loc, before ? &*before : nullptr, params.measure ? folded : -1);
      for (TopExp_Explorer ex(face, TopAbs_EDGE); ex.More(); ex.Next()) {
        const TopoDS_Edge edge = TopoDS::Edge(ex.Current());
        const Handle(Poly_PolygonOnTriangulation) & poly = BRep_Tool::PolygonOnTriangulation(edge, tri, loc);
        if (poly.IsNull()) continue;
        XEdgeNodes nodes;
        nodes.face = static_cast<uint32_t>(f - 1);
        nodes.edge = static_cast<uint32_t>(edges.FindIndex(edge) - 1);
        nodes.degenerated = BRep_Tool::Degenerated(edge);
        for (int k = 1; k <= poly->NbNodes(); ++k) nodes.nodes.push_back(static_cast<uint32_t>(poly->Node(k) - 1));
        out.edges.push_back(std::move(nodes));
      }
    }
    return out;
  });
}

}  // namespace cadmesh
