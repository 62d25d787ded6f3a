#include "brep.hpp"

#include <BRepAdaptor_Surface.hxx>
#include <BRepBndLib.hxx>
#include <BRepMesh_IncrementalMesh.hxx>
#include <BRep_Tool.hxx>
#include <IMeshTools_Parameters.hxx>
#include <BRepGProp.hxx>
#include <BinTools.hxx>
#include <Bnd_Box.hxx>
#include <GProp_GProps.hxx>
#include <GProp_PrincipalProps.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS.hxx>

#include <algorithm>
#include <cmath>
#include <vector>

namespace cadmesh {

rust::Vec<uint8_t> encode_shape(const TopoDS_Shape& shape) {
  std::ostringstream out(std::ios::binary);
  // Triangles are kept: faces that a STEP file gives only as tessellation have nothing else.
  BinTools::Write(shape, out, Standard_True, Standard_False, BinTools_FormatVersion_CURRENT);
  const std::string bytes = out.str();
  rust::Vec<uint8_t> v;
  v.reserve(bytes.size());
  for (char c : bytes) v.push_back(static_cast<uint8_t>(c));
  return v;
}

TopoDS_Shape decode_shape(rust::Slice<const uint8_t> bytes) {
  MemoryBuf buf(bytes.data(), bytes.size());
  std::istream in(&buf);
  TopoDS_Shape shape;
  BinTools::Read(shape, in);
  if (shape.IsNull()) throw std::runtime_error("B-rep bytes decode to an empty shape");
  return shape;
}

void describe_shape(TopoDS_Shape shape, XPrototype& proto) {
  TopTools_IndexedMapOfShape faces, edges, solids, shells;
  TopExp::MapShapes(shape, TopAbs_FACE, faces);
  TopExp::MapShapes(shape, TopAbs_EDGE, edges);
  TopExp::MapShapes(shape, TopAbs_SOLID, solids);
  TopExp::MapShapes(shape, TopAbs_SHELL, shells);
  proto.solids = solids.Extent();
  proto.shells = shells.Extent();
  proto.edges = edges.Extent();
  for (auto& n : proto.surface_types) n = 0;
  std::vector<bool> planar(faces.Extent() + 1, false);
  for (int i = 1; i <= faces.Extent(); ++i) {
    int type = GeomAbs_OtherSurface;
    const TopoDS_Face& face = TopoDS::Face(faces(i));
    if (!BRep_Tool::Surface(face).IsNull()) {
      BRepAdaptor_Surface surface(face, Standard_False);
      type = surface.GetType();
    }
    planar[i] = type == GeomAbs_Plane;
    proto.surface_types[std::min(type, 10)] += 1;
  }

  Bnd_Box box;
  BRepBndLib::Add(shape, box, Standard_False);
  for (auto& b : proto.bbox) b = 0.0;
  if (!box.IsVoid()) {
    box.Get(proto.bbox[0], proto.bbox[1], proto.bbox[2], proto.bbox[3], proto.bbox[4], proto.bbox[5]);
  }

  // Mass properties from a coarse triangulation (1 % of the size): exact integration over
  // B-splines took 5 s of a 9 s import on a 215-part plant, and signatures only need ~1 %.
  // The caller has already serialized the shape, so this triangulation is not stored.
  const double size = box.IsVoid() ? 0.0 : std::sqrt(box.SquareExtent());
  proto.area = proto.curved_area = proto.volume = 0.0;
  for (auto& m : proto.moments) m = 0.0;
  if (size <= 0.0) return;
  IMeshTools_Parameters coarse;
  coarse.Deflection = 0.01 * size;
  coarse.Angle = 0.5;
  coarse.InParallel = Standard_False;
  BRepMesh_IncrementalMesh mesher(shape, coarse);

  GProp_GProps surface_props;
  BRepGProp::SurfaceProperties(shape, surface_props, Standard_False, Standard_True);
  proto.area = surface_props.Mass();
  for (int i = 1; i <= faces.Extent(); ++i) {
    if (planar[i]) continue;
    GProp_GProps face_props;
    BRepGProp::SurfaceProperties(faces(i), face_props, Standard_False, Standard_True);
    proto.curved_area += face_props.Mass();
  }
  GProp_GProps* principal_of = &surface_props;
  GProp_GProps volume_props;
  if (solids.Extent() > 0) {
    BRepGProp::VolumeProperties(shape, volume_props, Standard_True, Standard_False, Standard_True);
    proto.volume = std::abs(volume_props.Mass());
    if (proto.volume > 0.0) principal_of = &volume_props;
  }
  double m[3] = {0, 0, 0};
  if (principal_of->Mass() != 0.0) principal_of->PrincipalProperties().Moments(m[0], m[1], m[2]);
  std::sort(m, m + 3);
  for (int i = 0; i < 3; ++i) proto.moments[i] = std::abs(m[i]);
}

}  // namespace cadmesh
