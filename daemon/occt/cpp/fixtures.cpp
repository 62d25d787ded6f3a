// Generated test solids and an XCAF STEP writer for them: the fixtures that the project commits
// so that its sample and baseline tests need no third-party file.
#include "bridge.hpp"
#include "common.hpp"
#include "document.hpp"

#include <BRepAlgoAPI_Cut.hxx>
#include <BRepAlgoAPI_Fuse.hxx>
#include <BRepAdaptor_Surface.hxx>
#include <BRepBndLib.hxx>
#include <BRepFilletAPI_MakeFillet.hxx>
#include <BRepPrimAPI_MakeBox.hxx>
#include <BRepPrimAPI_MakeCylinder.hxx>
#include <BRepPrimAPI_MakePrism.hxx>
#include <BRepBuilderAPI_MakePolygon.hxx>
#include <BRepBuilderAPI_MakeFace.hxx>
#include <BRepBuilderAPI_Transform.hxx>
#include <BRep_Builder.hxx>
#include <TopoDS_Compound.hxx>
#include <Bnd_Box.hxx>
#include <Interface_Static.hxx>
#include <Quantity_ColorRGBA.hxx>
#include <STEPCAFControl_Writer.hxx>
#include <TDataStd_Name.hxx>
#include <TopExp.hxx>
#include <TopExp_Explorer.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <TopoDS.hxx>
#include <XCAFDoc_ColorTool.hxx>
#include <XCAFDoc_DocumentTool.hxx>
#include <XCAFDoc_ShapeTool.hxx>
#include <gp_Ax2.hxx>
#include <gp_Trsf.hxx>

#include <cmath>
#include <vector>

namespace cadmesh {
namespace {

TopoDS_Shape cut(const TopoDS_Shape& a, const TopoDS_Shape& b) {
  BRepAlgoAPI_Cut op(a, b);
  if (!op.IsDone()) throw std::runtime_error("boolean cut failed");
  return op.Shape();
}

TopoDS_Shape fuse(const TopoDS_Shape& a, const TopoDS_Shape& b) {
  BRepAlgoAPI_Fuse op(a, b);
  if (!op.IsDone()) throw std::runtime_error("boolean fuse failed");
  return op.Shape();
}

// 120 x 80 x 8 mm plate with six 8 mm through holes.
TopoDS_Shape plate() {
  TopoDS_Shape s = BRepPrimAPI_MakeBox(120.0, 80.0, 8.0).Shape();
  for (double x : {20.0, 60.0, 100.0}) {
    for (double y : {20.0, 60.0}) {
      s = cut(s, BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(x, y, -1.0), gp::DZ()), 4.0, 10.0).Shape());
    }
  }
  return s;
}

// 60 x 40 x 30 mm block with every edge rounded at 5 mm.
TopoDS_Shape filleted_block() {
  TopoDS_Shape box = BRepPrimAPI_MakeBox(60.0, 40.0, 30.0).Shape();
  BRepFilletAPI_MakeFillet fillet(box);
  for (TopExp_Explorer ex(box, TopAbs_EDGE); ex.More(); ex.Next()) fillet.Add(5.0, TopoDS::Edge(ex.Current()));
  fillet.Build();
  if (!fillet.IsDone()) throw std::runtime_error("fillet failed");
  return fillet.Shape();
}

// A 30 mm pin, 60 mm long, drilled across by an 8 mm hole.
TopoDS_Shape cross_pin() {
  TopoDS_Shape pin = BRepPrimAPI_MakeCylinder(15.0, 60.0).Shape();
  TopoDS_Shape hole = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(-20.0, 0.0, 30.0), gp::DX()), 4.0, 40.0).Shape();
  return cut(pin, hole);
}

// An M8 x 20 hex-head screw (plain shank): hexagonal prism head fused to a cylinder.
TopoDS_Shape screw() {
  BRepBuilderAPI_MakePolygon hexagon;
  for (int i = 0; i < 6; ++i) {
    const double a = M_PI / 3.0 * i;
    hexagon.Add(gp_Pnt(7.5 * std::cos(a), 7.5 * std::sin(a), 0.0));
  }
  hexagon.Close();
  TopoDS_Face base = BRepBuilderAPI_MakeFace(hexagon.Wire());
  TopoDS_Shape head = BRepPrimAPI_MakePrism(base, gp_Vec(0, 0, 5.5)).Shape();
  TopoDS_Shape shank = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(0, 0, -20.0), gp::DZ()), 4.0, 20.0).Shape();
  return fuse(head, shank);
}

// A closed 100 mm housing with 4 mm walls (a solid with an inner void shell); `opening`
// "window" cuts a 20 x 20 mm window through the middle of its +x wall, "slot" a 60 x 6 mm slot
// near the top of that wall, through which the floor is seen only looking steeply down.
TopoDS_Shape housing(const std::string& opening) {
  TopoDS_Shape s = cut(BRepPrimAPI_MakeBox(100.0, 100.0, 100.0).Shape(),
                       BRepPrimAPI_MakeBox(gp_Pnt(4.0, 4.0, 4.0), 92.0, 92.0, 92.0).Shape());
  if (opening == "window") s = cut(s, BRepPrimAPI_MakeBox(gp_Pnt(94.0, 40.0, 40.0), 10.0, 20.0, 20.0).Shape());
  if (opening == "slot") s = cut(s, BRepPrimAPI_MakeBox(gp_Pnt(94.0, 20.0, 86.0), 10.0, 60.0, 6.0).Shape());
  return s;
}

// A 40 mm disk, 5 mm thick, with nine 1.5 mm holes whose walls come within 0.001 mm of its
// rim (a sliver of material, as thin walls left by a modelling slip are). At a coarse chord
// the rim's chords cut through the holes, and BRepMesh (OCCT 7.8.1) gives up on both caps
// at chord tolerances of 1 to 2 mm; it meshes them at 0.7 mm and finer.
TopoDS_Shape rim_holes_disk() {
  constexpr double kRadius = 20.0, kHole = 0.75, kWall = 0.001, kFirst = 0.39;
  constexpr int kHoles = 9;
  TopoDS_Shape s = BRepPrimAPI_MakeCylinder(kRadius, 5.0).Shape();
  const double d = kRadius - kWall - kHole;
  for (int k = 0; k < kHoles; ++k) {
    const double a = kFirst + 2.0 * M_PI * k / kHoles;
    const gp_Ax2 axis(gp_Pnt(d * std::cos(a), d * std::sin(a), -1.0), gp::DZ());
    s = cut(s, BRepPrimAPI_MakeCylinder(axis, kHole, 7.0).Shape());
  }
  return s;
}

TopoDS_Shape make(const std::string& kind) {
  if (kind == "housing") return housing("");
  if (kind == "housing_window") return housing("window");
  if (kind == "housing_slot") return housing("slot");
  if (kind == "block") return BRepPrimAPI_MakeBox(30.0, 30.0, 16.0).Shape();
  if (kind == "plate") return plate();
  if (kind == "filleted_block") return filleted_block();
  if (kind == "cross_pin") return cross_pin();
  if (kind == "screw") return screw();
  if (kind == "rim_holes_disk") return rim_holes_disk();
  throw std::runtime_error("unknown fixture shape '" + kind + "'");
}

// The planar face whose lowest point is highest: the top of every generated solid.
TopoDS_Shape top_face(const TopoDS_Shape& shape) {
  TopoDS_Shape best;
  double best_z = -1e300;
  for (TopExp_Explorer ex(shape, TopAbs_FACE); ex.More(); ex.Next()) {
    BRepAdaptor_Surface surface(TopoDS::Face(ex.Current()));
    if (surface.GetType() != GeomAbs_Plane) continue;
    Bnd_Box box;
    BRepBndLib::Add(ex.Current(), box);
    double x0, y0, z0, x1, y1, z1;
    box.Get(x0, y0, z0, x1, y1, z1);
    if (z0 > best_z) {
      best_z = z0;
      best = ex.Current();
    }
  }
  return best;
}

Quantity_Color color(const XColor& c) { return Quantity_Color(c.r, c.g, c.b, Quantity_TOC_sRGB); }

void set_name(const TDF_Label& label, rust::Str utf8) {
  const std::string s(utf8);
  TDataStd_Name::Set(label, TCollection_ExtendedString(s.c_str(), Standard_True));
}

// Writes `doc` as AP214 STEP with names and colours; `what` names it in errors.
void write_step(const ScopedDocument& doc, const std::string& path, const char* what) {
  STEPCAFControl_Writer writer;
  writer.SetColorMode(Standard_True);
  writer.SetNameMode(Standard_True);
  writer.SetLayerMode(Standard_False);
  Interface_Static::SetCVal("write.step.schema", "AP214IS");
  if (!writer.Transfer(doc.get(), STEPControl_AsIs)) throw std::runtime_error(std::string("STEP transfer of the ") + what + " failed");
  if (writer.Write(path.c_str()) != IFSelect_RetDone) throw std::runtime_error("cannot write " + path);
}

}  // namespace

void write_fixture_step(rust::Str path, rust::Str assembly_name, const rust::Vec<rust::String>& group_names,
                        const rust::Vec<XFixturePart>& parts, const rust::Vec<XFixtureInstance>& instances) {
  guarded("fixture writer", [&]() {
    ScopedDocument doc;
    Handle(XCAFDoc_ShapeTool) st = XCAFDoc_DocumentTool::ShapeTool(doc.get()->Main());
    Handle(XCAFDoc_ColorTool) ct = XCAFDoc_DocumentTool::ColorTool(doc.get()->Main());

    std::vector<TDF_Label> protos;
    for (const XFixturePart& part : parts) {
      const TopoDS_Shape shape = make(std::string(part.shape));
      const TDF_Label label = st->AddShape(shape, Standard_False);
      set_name(label, part.name);
      ct->SetColor(label, color(part.color), XCAFDoc_ColorSurf);
      if (part.face_color.a > 0.0f) {
        const TDF_Label face = st->AddSubShape(label, top_face(shape));
        if (!face.IsNull()) ct->SetColor(face, color(part.face_color), XCAFDoc_ColorSurf);
      }
      protos.push_back(label);
    }

    // A single part written without instances is a plain part file, not an assembly.
    if (instances.empty()) {
      if (protos.size() != 1) throw std::runtime_error("a fixture without instances has exactly one part");
    } else {
      const TDF_Label root = st->NewShape();
      set_name(root, assembly_name);
      std::vector<TDF_Label> groups;
      for (const rust::String& name : group_names) {
        const TDF_Label group = st->NewShape();
        set_name(group, name);
        groups.push_back(group);
      }
      std::vector<int> copies(parts.size(), 0);
      std::vector<std::vector<std::pair<TDF_Label, TopLoc_Location>>> group_members(groups.size());
      for (const XFixtureInstance& inst : instances) {
        if (inst.part >= protos.size()) throw std::runtime_error("fixture instance names an unknown part");
        gp_Trsf rotation, translation;
        rotation.SetRotation(gp_Ax1(gp::Origin(), gp::DZ()), inst.rotation_z * M_PI / 180.0);
        translation.SetTranslation(gp_Vec(inst.translation[0], inst.translation[1], inst.translation[2]));
        const TopLoc_Location loc(translation * rotation);
        if (inst.group < 0) {
          st->AddComponent(root, protos[inst.part], loc);
        } else {
          if (static_cast<size_t>(inst.group) >= groups.size()) throw std::runtime_error("unknown fixture group");
          st->AddComponent(groups[inst.group], protos[inst.part], loc);
        }
      }
      for (const TDF_Label& group : groups) st->AddComponent(root, group, TopLoc_Location());
      st->UpdateAssemblies();
    }

    write_step(doc, std::string(path), "fixture");
  });
}

// A plant of `parts` distinct parts in skids of 40, each part a frame of `bodies` solids (the
// fixtures' plate, filleted block, cross-drilled pin and windowed housing, each body a full
// copy of its geometry, as an export without instancing writes them), named and coloured, each
// fastened by `fasteners` instances of one screw: a large STEP file of the kind
// ../shared/fixtures/step/large holds, at any size.
void write_large_step(rust::Str path, uint32_t parts, uint32_t bodies, uint32_t fasteners) {
  guarded("large fixture writer", [&]() {
    ScopedDocument doc;
    Handle(XCAFDoc_ShapeTool) st = XCAFDoc_DocumentTool::ShapeTool(doc.get()->Main());
    Handle(XCAFDoc_ColorTool) ct = XCAFDoc_DocumentTool::ColorTool(doc.get()->Main());
    const std::vector<TopoDS_Shape> solids{make("plate"), make("filleted_block"), make("cross_pin"),
                                           make("housing_window")};
    const std::vector<Quantity_Color> palette{
        Quantity_Color(0.55, 0.60, 0.68, Quantity_TOC_sRGB), Quantity_Color(0.80, 0.20, 0.15, Quantity_TOC_sRGB),
        Quantity_Color(0.95, 0.75, 0.10, Quantity_TOC_sRGB), Quantity_Color(0.20, 0.45, 0.75, Quantity_TOC_sRGB),
        Quantity_Color(0.30, 0.60, 0.30, Quantity_TOC_sRGB), Quantity_Color(0.15, 0.15, 0.17, Quantity_TOC_sRGB)};
    const TDF_Label root = st->NewShape();
    set_name(root, "Generated plant");
    const TDF_Label screw = st->AddShape(make("screw"), Standard_False);
    set_name(screw, "Screw M8x20");
    ct->SetColor(screw, palette[5], XCAFDoc_ColorSurf);
    const int per_skid = 40;
    std::vector<TDF_Label> skids;
    BRep_Builder builder;
    for (uint32_t p = 0; p < parts; ++p) {
      if (p % per_skid == 0) {
        skids.push_back(st->NewShape());
        set_name(skids.back(), "Skid " + std::to_string(skids.size()));
      }
      TopoDS_Compound frame;
      builder.MakeCompound(frame);
      for (uint32_t k = 0; k < bodies; ++k) {
        gp_Trsf at;
        at.SetTranslation(gp_Vec(130.0 * (k % 4), 130.0 * (k / 4), 0.0));
        // Which solid goes where varies from part to part (a small linear congruential
        // sequence), so parts are distinct shapes, not copies the cache would share.
        const uint32_t pick = (p * 2654435761u + k * 40503u) >> 13;
        builder.Add(frame, BRepBuilderAPI_Transform(solids[pick % solids.size()], at, Standard_True).Shape());
      }
      const TDF_Label part = st->AddShape(frame, Standard_False);
      char name[32];
      std::snprintf(name, sizeof name, "Frame %05u", p + 1);
      set_name(part, name);
      ct->SetColor(part, palette[p % 5], XCAFDoc_ColorSurf);
      gp_Trsf place;
      place.SetTranslation(gp_Vec(600.0 * (p % 8), 600.0 * ((p % per_skid) / 8), 0.0));
      st->AddComponent(skids.back(), part, TopLoc_Location(place));
      for (uint32_t f = 0; f < fasteners; ++f) {
        gp_Trsf bolt;
        bolt.SetTranslation(gp_Vec(600.0 * (p % 8) + 25.0 * f, 600.0 * ((p % per_skid) / 8) - 30.0, 0.0));
        st->AddComponent(skids.back(), screw, TopLoc_Location(bolt));
      }
    }
    for (size_t s = 0; s < skids.size(); ++s) {
      gp_Trsf place;
      place.SetTranslation(gp_Vec(0.0, 4000.0 * s, 0.0));
      st->AddComponent(root, skids[s], TopLoc_Location(place));
    }
    st->UpdateAssemblies();
    write_step(doc, std::string(path), "plant");
  });
}

}  // namespace cadmesh
