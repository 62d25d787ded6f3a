// STEP → XCAF document → flat XDocument, in one call.
#include "bridge.hpp"
#include "brep.hpp"
#include "document.hpp"
#include "metadata.hpp"
#include "wire_repair.hpp"

#include <BRep_Tool.hxx>
#include <Interface_Static.hxx>
#include <STEPConstruct_UnitContext.hxx>
#include <StepRepr_GlobalUncertaintyAssignedContext.hxx>
#include <StepRepr_GlobalUnitAssignedContext.hxx>
#include <ShapeBuild_ReShape.hxx>
#include <StepData_Factors.hxx>
#include <StepData_StepModel.hxx>
#include <StepGeom_GeomRepContextAndGlobUnitAssCtxAndGlobUncertaintyAssCtx.hxx>
#include <XSControl_WorkSession.hxx>
#include <XSControl_TransferReader.hxx>
#include <Interface_Check.hxx>
#include <Interface_CheckIterator.hxx>
#include <Interface_InterfaceModel.hxx>
#include <TCollection_HAsciiString.hxx>
#include <ShapeFix_Shape.hxx>
#include <ShapeFix_Solid.hxx>
#include <ShapeFix_Wire.hxx>
#include <TopoDS.hxx>
#include <OSD_Parallel.hxx>
#include <TopExp_Explorer.hxx>
#include <Quantity_ColorRGBA.hxx>
#include <STEPCAFControl_ExternFile.hxx>
#include <STEPCAFControl_Reader.hxx>
#include <IGESCAFControl_Reader.hxx>
#include <IGESData_GlobalSection.hxx>
#include <IGESData_IGESModel.hxx>
#include <BRepTools.hxx>
#include <BRep_Builder.hxx>
#include <TDataStd_Name.hxx>
#include <TCollection_ExtendedString.hxx>
#include <TCollection_HAsciiString.hxx>
#include <STEPControl_Reader.hxx>
#include <Standard_Version.hxx>
#include <TColStd_SequenceOfAsciiString.hxx>
#include <TDF_Label.hxx>
#include <TDF_LabelSequence.hxx>
#include <TDF_Tool.hxx>
#include <TDataStd_Name.hxx>
#include <TDocStd_Document.hxx>
#include <TopExp.hxx>
#include <TopLoc_Location.hxx>
#include <TopTools_IndexedMapOfShape.hxx>
#include <UnitsMethods.hxx>
#include <XCAFApp_Application.hxx>
#include <XCAFDoc_ColorTool.hxx>
#include <XCAFDoc_DocumentTool.hxx>
#include <XCAFDoc_ShapeTool.hxx>
#include <gp_Trsf.hxx>

#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <functional>
#include <mutex>
#include <string_view>
#include <unistd.h>
#include <vector>
#include <chrono>
#include <map>

namespace cadmesh {

rust::String occt_version() { return rust::String(OCC_VERSION_COMPLETE); }

namespace {

constexpr const char* kNoHealing = "cadmesh.noheal";

void disable_transfer_healing() {
  static std::once_flag once;
  std::call_once(once, []() { Interface_Static::Init("step", "cadmesh.noheal.exec.op", 't', ""); });
  // An empty resource name makes the translator take its operators from the static parameters,
  // where the sequence above exists and is empty.
  Interface_Static::SetCVal("read.step.resource.name", "");
  Interface_Static::SetCVal("read.step.sequence", kNoHealing);
}

// The precision the translator works with: the file's length uncertainty in document units (the
// largest any representation context declares), else OCCT's user precision.
double file_precision(STEPControl_Reader& reader) {
  double precision = 0.0;
  Handle(StepData_StepModel) model = Handle(StepData_StepModel)::DownCast(reader.WS()->Model());
  if (!model.IsNull()) {
    const StepData_Factors factors;
    for (int i = 1; i <= model->NbEntities(); ++i) {
      Handle(StepGeom_GeomRepContextAndGlobUnitAssCtxAndGlobUncertaintyAssCtx) context =
          Handle(StepGeom_GeomRepContextAndGlobUnitAssCtxAndGlobUncertaintyAssCtx)::DownCast(model->Value(i));
      if (context.IsNull()) continue;
      STEPConstruct_UnitContext unit;
      unit.ComputeFactors(context->GlobalUnitAssignedContext(), factors);
      unit.ComputeTolerance(context->GlobalUncertaintyAssignedContext());
      if (unit.HasUncertainty()) precision = std::max(precision, unit.Uncertainty() * unit.LengthFactor());
    }
  }
  if (!(precision > 0.0)) precision = Interface_Static::RVal("read.precision.val");
  return std::max(precision, 1e-7);
}

// What STEP's "FromSTEP" FixShape sequence does during the transfer, on one part: the same
// ShapeFix_Shape with the resource file's settings and the translator's precision (with it,
// the meshes of the real fixtures come out as with OCCT's own in-transfer healing).
TopoDS_Shape heal_shape(const TopoDS_Shape& shape, double precision, Handle(ShapeBuild_ReShape)& history) {
  // Tessellated-only faces (AP242) have no surface: there is nothing to heal, and ShapeFix
  // dereferences the surface (a crash on the NIST test model).
  for (TopExp_Explorer ex(shape, TopAbs_FACE); ex.More(); ex.Next()) {
    if (BRep_Tool::Surface(TopoDS::Face(ex.Current())).IsNull()) return shape;
  }
  Handle(ShapeFix_Shape) fix = new ShapeFix_Shape;
  fix->Init(shape);
  fix->SetPrecision(precision);
  fix->SetMinTolerance(1e-7);
  fix->SetMaxTolerance(std::max(precision, Interface_Static::RVal("read.maxprecision.val")));
  fix->FixSolidTool()->CreateOpenSolidMode() = Standard_False;
  fix->FixVertexPositionMode() = 0;
  Handle(ShapeFix_Wire) wire = fix->FixWireTool();
  wire->ModifyTopologyMode() = Standard_False;
  wire->ModifyGeometryMode() = Standard_True;
  wire->ClosedWireMode() = Standard_True;
  wire->PreferencePCurveMode() = Standard_True;
  fix->Perform();
  history = fix->Context();
  const TopoDS_Shape healed = fix->Shape();
  return healed.IsNull() ? shape : healed;
}

std::string entry_of(const TDF_Label& label) {
  TCollection_AsciiString entry;
  TDF_Tool::Entry(label, entry);
  return entry.ToCString();
}

rust::Vec<uint16_t> name_of(const TDF_Label& label) {
  Handle(TDataStd_Name) name;
  if (label.IsNull() || !label.FindAttribute(TDataStd_Name::GetID(), name)) return {};
  return utf16(name->Get());
}

std::array<double, 12> matrix_of(const TopLoc_Location& loc) {
  const gp_Trsf t = loc.Transformation();
  std::array<double, 12> m{};
  for (int r = 1; r <= 3; ++r) {
    for (int c = 1; c <= 4; ++c) m[(r - 1) * 4 + (c - 1)] = t.Value(r, c);
  }
  return m;
}

bool is_validation_key(const std::vector<uint16_t>& key) {
  static const std::string prefix = "validation ";
  return key.size() >= prefix.size() && std::equal(prefix.begin(), prefix.end(), key.begin());
}

void append_metadata(const std::vector<MetadataEntry>& metadata, rust::Vec<XMetadata>& out) {
  for (const auto& [key, value] : metadata) {
    XMetadata m;
    for (uint16_t c : key) m.key.push_back(c);
    for (uint16_t c : value) m.value.push_back(c);
    out.push_back(std::move(m));
  }
}

class Walker {
 public:
  Walker(const Handle(TDocStd_Document) & doc, XDocument& out, const ProgressSink& progress,
         const std::map<std::string, std::vector<MetadataEntry>>& products)
      : shapes_(XCAFDoc_DocumentTool::ShapeTool(doc->Main())),
        colors_(XCAFDoc_DocumentTool::ColorTool(doc->Main())),
        doc_(doc),
        products_(products),
        out_(out),
        progress_(progress) {}

  void run() {
    TDF_LabelSequence roots;
    shapes_->GetFreeShapes(roots);
    for (int i = 1; i <= roots.Length(); ++i) {
      visit(roots.Value(i), TDF_Label(), -1, TopLoc_Location());
    }
    intern_colour_table();
  }

 private:
  // `label` is the referred shape (prototype or assembly); `occurrence` the reference label that
  // placed it, null for a root.
  void visit(const TDF_Label& label, const TDF_Label& occurrence, int parent, const TopLoc_Location& loc) {
    if (progress_.should_stop()) throw Stopped{};
    XNode node;
    node.parent = parent;
    node.name = name_of(label);
    node.instance_name = name_of(occurrence);
    node.transform = matrix_of(loc);
    node.prototype = -1;
    node.color = -1;
    if (!occurrence.IsNull()) node.color = color_of(occurrence);
    node.entry = entry_of(label);
    const int index = static_cast<int>(out_.nodes.size());

    if (shapes_->IsAssembly(label)) {
      if (node.color < 0) node.color = color_of(label);
      std::vector<MetadataEntry> metadata;
      if (auto found = products_.find(std::string(node.entry)); found != products_.end()) metadata = found->second;
      const StatedProperties stated = label_metadata(doc_, label, metadata);
      assembly_stated_.push_back(stated);
      if (stated.any()) stated_assemblies_.emplace_back(index, stated);
      append_metadata(metadata, node.metadata);
      node_locs_.push_back(loc);
      out_.nodes.push_back(std::move(node));
      TDF_LabelSequence components;
      shapes_->GetComponents(label, components, Standard_False);
      for (int i = 1; i <= components.Length(); ++i) {
        const TDF_Label component = components.Value(i);
        TDF_Label referred;
        if (!shapes_->GetReferredShape(component, referred)) continue;
        visit(referred, component, index, shapes_->GetLocation(component));
      }
      return;
    }
    node.prototype = prototype_of(label);
    node_locs_.push_back(loc);
    out_.nodes.push_back(std::move(node));
  }

  int prototype_of(const TDF_Label& label) {
    const std::string entry = entry_of(label);
    auto found = prototypes_.find(entry);
    if (found != prototypes_.end()) return found->second;

    const TopoDS_Shape shape = shapes_->GetShape(label);
    XPrototype proto;
    proto.name = name_of(label);
    proto.entry = entry;
    proto.color = color_of(label);
    TopTools_IndexedMapOfShape faces;
    TopExp::MapShapes(shape, TopAbs_FACE, faces);
    std::vector<int> face_colors(faces.Extent(), -1);
    assign_subshape_colors(label, faces, face_colors);
    for (int c : face_colors) proto.face_colors.push_back(c);
    std::vector<MetadataEntry> metadata;
    if (auto found_product = products_.find(entry); found_product != products_.end()) metadata = found_product->second;
    StatedProperties stated = label_metadata(doc_, label, metadata);
    // The translator attaches a multi-body part's validation properties to its first body as
    // well as to the part (seen on a Creo AP242 file): there they describe the whole part.
    for (const StatedProperties& of_assembly : assembly_stated_) {
      if (stated.has_volume == of_assembly.has_volume && stated.has_area == of_assembly.has_area &&
          stated.volume == of_assembly.volume && stated.area == of_assembly.area && (stated.has_volume || stated.has_area)) {
        stated = StatedProperties{};
        metadata.erase(std::remove_if(metadata.begin(), metadata.end(),
                                      [](const MetadataEntry& e) { return is_validation_key(e.first); }),
                       metadata.end());
        break;
      }
    }
    stated_.push_back(stated);
    append_metadata(metadata, proto.metadata);

    const int index = static_cast<int>(out_.prototypes.size());
    out_.prototypes.push_back(std::move(proto));
    prototypes_.emplace(entry, index);
    shapes_of_.push_back(shape);
    return index;
  }

 public:
  // Serializes and describes every prototype found by run(), in parallel where no two share a
  // face (OCCT algorithms are safe on distinct shapes, not on one shape from two threads).
  void describe_prototypes(double precision) {
    precision_ = precision;
    const int n = static_cast<int>(shapes_of_.size());
    std::map<const TopoDS_TShape*, int> owner;
    std::vector<bool> shared(n, false);
    for (int i = 0; i < n; ++i) {
      for (TopAbs_ShapeEnum kind : {TopAbs_FACE, TopAbs_EDGE}) {
        for (TopExp_Explorer ex(shapes_of_[i], kind); ex.More(); ex.Next()) {
          auto [it, fresh] = owner.emplace(ex.Current().TShape().get(), i);
          if (!fresh && it->second != i) shared[i] = shared[it->second] = true;
        }
      }
    }
    std::vector<std::string> errors(n), notes(n), mismatches(n);
    // Each step's time per part, summed into the document's phases after: what the describe
    // phase spends where (the import benchmark prints them).
    enum Step { Heal, Repair, Serialize, Summary, Validation, Steps };
    static const char* const step_names[Steps] = {"describe: heal", "describe: repair wires", "describe: serialize",
                                                  "describe: summary", "describe: validation"};
    std::vector<std::array<double, Steps>> spent(n, std::array<double, Steps>{});
    auto one = [&](int i) {
      if (progress_.should_stop()) return;
      auto since = std::chrono::steady_clock::now();
      const auto lap_step = [&](Step step) {
        const auto now = std::chrono::steady_clock::now();
        spent[i][step] += std::chrono::duration<double>(now - since).count();
        since = now;
      };
      // Healing is a repair, not a requirement: a part it fails on is kept as the file has it.
      try {
        Handle(ShapeBuild_ReShape) history;
        const TopoDS_Shape healed = heal_shape(shapes_of_[i], precision_, history);
        if (!history.IsNull()) remap_face_colors(shapes_of_[i], healed, history, out_.prototypes[i].face_colors);
        shapes_of_[i] = healed;
      } catch (const Standard_Failure& e) {
        notes[i] = failure_message(e);
      } catch (const std::exception& e) {
        notes[i] = e.what();
      }
      lap_step(Heal);
      try {
        Handle(BRepTools_ReShape) repairs = new BRepTools_ReShape;
        int repaired = 0;
        const TopoDS_Shape whole = repair_doubled_wires(shapes_of_[i], repairs, repaired);
        if (repaired > 0) {
          remap_face_colors(shapes_of_[i], whole, repairs, out_.prototypes[i].face_colors);
          shapes_of_[i] = whole;
        }
      } catch (const Standard_Failure&) {
        // A repair is a bonus: the part stays as healing left it.
      }
      lap_step(Repair);
      try {
        out_.prototypes[i].brep = encode_shape(shapes_of_[i]);
        lap_step(Serialize);
        describe_shape(shapes_of_[i], out_.prototypes[i]);
        lap_step(Summary);
      } catch (const Standard_Failure& e) {
        errors[i] = failure_message(e);
      } catch (const std::exception& e) {
        errors[i] = e.what();
      }
      // Checking what the file states is a report, never a reason to fail the part.
      try {
        mismatches[i] = validation_mismatch(stated_[i], shapes_of_[i]);
      } catch (const Standard_Failure& e) {
        mismatches[i] = "its validation properties could not be checked (" + failure_message(e) + ")";
      }
      lap_step(Validation);
    };
    std::vector<int> parallel, serial;
    for (int i = 0; i < n; ++i) (shared[i] ? serial : parallel).push_back(i);
    OSD_Parallel::For(0, static_cast<int>(parallel.size()), [&](int k) { one(parallel[k]); });
    for (int i : serial) one(i);
    if (progress_.should_stop()) throw Stopped{};
    for (int step = 0; step < Steps; ++step) {
      double seconds = 0.0;
      for (const auto& part : spent) seconds += part[step];
      out_.phases.push_back(rust::String(step_names[step]));
      out_.phase_seconds.push_back(seconds);
    }
    for (int i = 0; i < n; ++i) {
      std::string name;
      for (uint16_t c : out_.prototypes[i].name) name.push_back(c < 0x80 ? static_cast<char>(c) : '?');
      const std::string part = "part '" + name + "' (" + std::string(out_.prototypes[i].entry) + ")";
      if (!errors[i].empty()) throw std::runtime_error(part + ": " + errors[i]);
      if (!notes[i].empty()) out_.warnings.push_back(rust::String::lossy(part + ": shape healing failed (" + notes[i] + "); kept as the file has it"));
      if (!mismatches[i].empty()) out_.warnings.push_back(rust::String::lossy(part + ": " + mismatches[i]));
    }
    check_assemblies();
  }

 private:
  // An assembly's stated validation properties against its parts' B-reps (healed): volumes and
  // areas summed over every occurrence under it, centroids weighted by them, all placed in the
  // assembly's own frame. Only files that state them for an assembly pay for the measuring.
  void check_assemblies() {
    if (stated_assemblies_.empty()) return;
    std::vector<std::vector<int>> children(out_.nodes.size());
    for (size_t i = 0; i < out_.nodes.size(); ++i) {
      if (out_.nodes[i].parent >= 0) children[out_.nodes[i].parent].push_back(static_cast<int>(i));
    }
    std::map<int, MeasuredProperties> measured;
    for (const auto& [root, stated] : stated_assemblies_) {
      if (progress_.should_stop()) throw Stopped{};
      MeasuredProperties sum;
      gp_XYZ by_volume(0, 0, 0), by_area(0, 0, 0);
      std::string failure;
      std::vector<std::pair<int, TopLoc_Location>> todo{{root, TopLoc_Location()}};
      while (!todo.empty()) {
        const auto [i, loc] = todo.back();
        todo.pop_back();
        const int p = out_.nodes[i].prototype;
        if (p >= 0) {
          auto found = measured.find(p);
          if (found == measured.end()) {
            MeasuredProperties m;
            try {
              m = measure_properties(shapes_of_[p]);
            } catch (const Standard_Failure& e) {
              failure = failure_message(e);
            }
            found = measured.emplace(p, m).first;
          }
          const MeasuredProperties& m = found->second;
          const gp_Trsf t = loc.Transformation();
          sum.volume += m.volume;
          sum.area += m.area;
          by_volume += m.volume * m.volume_centroid.Transformed(t).XYZ();
          by_area += m.area * m.area_centroid.Transformed(t).XYZ();
          if (!m.box.IsVoid()) sum.box.Add(m.box.Transformed(t));
        }
        for (int c : children[i]) todo.emplace_back(c, loc * node_locs_[c]);
      }
      if (sum.volume > 0.0) sum.volume_centroid = gp_Pnt(by_volume / sum.volume);
      if (sum.area > 0.0) sum.area_centroid = gp_Pnt(by_area / sum.area);
      std::string name;
      for (uint16_t c : out_.nodes[root].name) name.push_back(c < 0x80 ? static_cast<char>(c) : '?');
      const std::string assembly = "assembly '" + name + "' (" + std::string(out_.nodes[root].entry) + ")";
      const std::string mismatch =
          failure.empty() ? compare_properties(stated, sum)
                          : "its validation properties could not be checked (" + failure + ")";
      if (!mismatch.empty()) {
        out_.warnings.push_back(rust::String::lossy(assembly + ", its parts' B-reps summed: " + mismatch));
      }
    }
  }

  // Colours on sub-shape labels (solids, shells, faces) of a part, resolved per face. Colours on
  // faces win over colours on the bodies that contain them.
  void assign_subshape_colors(const TDF_Label& label, const TopTools_IndexedMapOfShape& faces,
                              std::vector<int>& face_colors) {
    TDF_LabelSequence subs;
    shapes_->GetSubShapes(label, subs);
    for (int pass = 0; pass < 2; ++pass) {
      for (int i = 1; i <= subs.Length(); ++i) {
        const TDF_Label sub = subs.Value(i);
        const int color = color_of(sub);
        if (color < 0) continue;
        TopoDS_Shape shape = shapes_->GetShape(sub);
        const bool is_face = shape.ShapeType() == TopAbs_FACE;
        if ((pass == 0) == is_face) continue;
        TopTools_IndexedMapOfShape sub_faces;
        TopExp::MapShapes(shape, TopAbs_FACE, sub_faces);
        for (int f = 1; f <= sub_faces.Extent(); ++f) {
          const int index = faces.FindIndex(sub_faces(f));
          if (index > 0) face_colors[index - 1] = color;
        }
      }
    }
  }

  // Face colours were found on the translated faces; healing may have replaced, split or
  // removed some. Carry each colour to whatever its face became.
  static void remap_face_colors(const TopoDS_Shape& before, const TopoDS_Shape& after,
                                const Handle(BRepTools_ReShape)& history, rust::Vec<int32_t>& colors) {
    TopTools_IndexedMapOfShape old_faces, new_faces;
    TopExp::MapShapes(before, TopAbs_FACE, old_faces);
    TopExp::MapShapes(after, TopAbs_FACE, new_faces);
    if (old_faces.Extent() != static_cast<int>(colors.size())) return;
    std::vector<int32_t> remapped(new_faces.Extent(), -1);
    for (int i = 1; i <= old_faces.Extent(); ++i) {
      const int32_t c = colors[i - 1];
      if (c < 0) continue;
      const TopoDS_Shape now = history->Apply(old_faces(i));
      if (now.IsNull()) continue;
      for (TopExp_Explorer ex(now, TopAbs_FACE); ex.More(); ex.Next()) {
        const int index = new_faces.FindIndex(ex.Current());
        if (index > 0) remapped[index - 1] = c;
      }
    }
    colors.clear();
    for (int32_t c : remapped) colors.push_back(c);
  }

  int color_of(const TDF_Label& label) {
    Quantity_ColorRGBA rgba;
    if (!colors_->GetColor(label, XCAFDoc_ColorSurf, rgba) && !colors_->GetColor(label, XCAFDoc_ColorGen, rgba)) {
      return -1;
    }
    return intern(rgba);
  }

  // The index of a colour in the document's table, as the file states it (sRGB).
  int intern(const Quantity_ColorRGBA& rgba) {
    Standard_Real r, g, b;
    rgba.GetRGB().Values(r, g, b, Quantity_TOC_sRGB);
    XColor c{static_cast<float>(r), static_cast<float>(g), static_cast<float>(b), rgba.Alpha()};
    for (size_t i = 0; i < out_.colors.size(); ++i) {
      const XColor& o = out_.colors[i];
      if (o.r == c.r && o.g == c.g && o.b == c.b && o.a == c.a) return static_cast<int>(i);
    }
    out_.colors.push_back(c);
    return static_cast<int>(out_.colors.size() - 1);
  }

  // Colours that no face uses (curve and edge colours) still belong to the file's table.
  void intern_colour_table() {
    TDF_LabelSequence table;
    colors_->GetColors(table);
    for (int i = 1; i <= table.Length(); ++i) {
      Quantity_ColorRGBA rgba;
      if (colors_->GetColor(table.Value(i), rgba)) intern(rgba);
    }
  }

  Handle(XCAFDoc_ShapeTool) shapes_;
  Handle(XCAFDoc_ColorTool) colors_;
  Handle(TDocStd_Document) doc_;
  const std::map<std::string, std::vector<MetadataEntry>>& products_;
  XDocument& out_;
  const ProgressSink& progress_;
  std::map<std::string, int> prototypes_;
  std::vector<TopoDS_Shape> shapes_of_;
  std::vector<StatedProperties> stated_;           // per prototype
  std::vector<StatedProperties> assembly_stated_;  // of the assemblies met so far
  // Assemblies (node index) that state validation properties, and what they state.
  std::vector<std::pair<int, StatedProperties>> stated_assemblies_;
  // Per node, its placement in its parent (a root's in the world).
  std::vector<TopLoc_Location> node_locs_;
  double precision_ = 1e-7;
};

// The translator's messages about the file, one line each, naming the entity ("#1234
// StepShape_AdvancedFace"); at most kMaxChecks per phase, then a count of the rest.
constexpr int kMaxChecks = 40;

void append_checks(const Interface_CheckIterator& checks, const Handle(Interface_InterfaceModel)& model,
                   const char* phase, rust::Vec<rust::String>& out) {
  int shown = 0, more = 0;
  for (checks.Start(); checks.More(); checks.Next()) {
    const Handle(Interface_Check)& check = checks.Value();
    if (check.IsNull()) continue;
    const int number = checks.Number();
    std::string where = "file";
    if (number > 0 && !model.IsNull() && number <= model->NbEntities()) {
      const Handle(Standard_Transient) entity = model->Value(number);
      const Handle(TCollection_HAsciiString) label = entity.IsNull() ? nullptr : model->StringLabel(entity);
      where = label.IsNull() ? "entity " + std::to_string(number) : std::string(label->ToCString());
      if (!entity.IsNull()) where += std::string(" ") + entity->DynamicType()->Name();
    }
    auto add = [&](const char* kind, Standard_CString text) {
      if (shown < kMaxChecks) {
        out.push_back(rust::String::lossy(std::string(phase) + ", " + where + ": " + kind + ": " + (text ? text : "")));
        ++shown;
      } else {
        ++more;
      }
    };
    for (int i = 1; i <= check->NbFails(); ++i) add("fail", check->CFail(i));
    for (int i = 1; i <= check->NbWarnings(); ++i) add("warning", check->CWarning(i));
  }
  if (more > 0) out.push_back(rust::String::lossy(std::string(phase) + ": " + std::to_string(more) + " more messages"));
}

}  // namespace

// The STEP translator reads its settings from process-wide statics (Interface_Static), which
// every import sets, and shares protocol singletons; two imports at once in one process race on
// them and corrupt the heap (seen as "malloc(): unaligned tcache chunk" in a test binary that
// imported on two threads). Imports in one process therefore take turns; the daemon runs them
// in parallel in separate worker processes.
static std::mutex& step_reader_mutex() {
  static std::mutex m;
  return m;
}

static XDocument import_step(rust::Slice<const uint8_t> data, rust::Str file_name, rust::Str directory,
                             const ProgressSink& progress);

XDocument read_step(rust::Slice<const uint8_t> data, rust::Str file_name, rust::Str directory,
                    const ProgressSink& progress) {
  try {
    return import_step(data, file_name, directory, progress);
  } catch (const Stopped&) {
    XDocument stopped;
    stopped.unit_to_meter = 0.001;
    stopped.stopped = true;
    return stopped;
  }
}

namespace {

enum class CadFormat { Step, Iges, Brep };

// The same test as the Rust side's `source::detect` (which has already refused anything else):
// a BREP header, an IGES record with its section letter in column 73, else STEP.
CadFormat detect_format(rust::Slice<const uint8_t> data) {
  const std::string_view text(reinterpret_cast<const char*>(data.data()), std::min<size_t>(data.size(), 4096));
  size_t at = text.rfind("\xEF\xBB\xBF", 0) == 0 ? 3 : 0;
  while (at < text.size() && std::isspace(static_cast<unsigned char>(text[at]))) ++at;
  const std::string_view rest = text.substr(at);
  if (rest.rfind("DBRep_DrawableShape", 0) == 0 || rest.rfind("CASCADE Topology V", 0) == 0) return CadFormat::Brep;
  const std::string_view first = text.substr(0, text.find('\n'));
  if (first.size() >= 80 && (first[72] == 'S' || first[72] == 'G')) return CadFormat::Iges;
  return CadFormat::Step;
}

// What a reader leaves for the common part of an import: the translator's precision.
struct Read {
  double precision = 1e-7;
  // STEP only: per label entry, its product's metadata.
  std::map<std::string, std::vector<MetadataEntry>> products;
};

// `lap(phase)` marks the end of a phase (parse, transfer) for the document's timings.
using Lap = std::function<void(const char*)>;

// `directory` is where the files a multi-file assembly refers to have been put: OCCT resolves
// those names against the directory of the name the main file is read under, and opens them.
Read read_step_into(const ScopedDocument& doc, rust::Slice<const uint8_t> data, const std::string& name,
                    const std::string& directory, const ProgressSink& progress, XDocument& out,
                    const Lap& lap) {
  STEPCAFControl_Reader reader;
  reader.SetColorMode(Standard_True);
  reader.SetNameMode(Standard_True);
  reader.SetLayerMode(Standard_True);
  // Validation properties (volume, area, centroid) land on the labels, in model units.
  reader.SetPropsMode(Standard_True);
  // Names arrive byte for byte (ISO 8859-1 maps each byte to the same code point); the Rust
  // side decides between UTF-8 and a Windows code page. \X2\ escapes are decoded by OCCT.
  Interface_Static::SetCVal("read.step.codepage", "iso8859-1");
  // AP242 files may carry tessellated-only bodies; without this they would import empty.
  Interface_Static::SetIVal("read.step.tessellated", 1);
  // Shape healing runs later, per part and in parallel (heal_shape); during the transfer it is
  // serial and took 1.3 s of a 1.9 s translation on a 215-part plant. An operator sequence
  // that names no operator makes the translator's ShapeProcess step a no-op.
  disable_transfer_healing();
  progress.report(0.0, "parse");
  MemoryBuf buf(data.data(), data.size());
  std::istream in(&buf);
  const std::string located = (std::filesystem::path(directory) / name).string();
  const IFSelect_ReturnStatus status = reader.ReadStream(located.c_str(), in);
  if (status != IFSelect_RetDone) {
    throw std::runtime_error("the STEP reader could not parse the file (status " + std::to_string(status) + ")");
  }
  if (progress.should_stop()) throw Stopped{};
  append_checks(reader.ChangeReader().WS()->ModelCheckList(), reader.ChangeReader().WS()->Model(), "reading", out.warnings);
  lap("parse");
  Read read;
  read.precision = file_precision(reader.ChangeReader());
  TColStd_SequenceOfAsciiString lengths, angles, solid_angles;
  reader.ChangeReader().FileUnits(lengths, angles, solid_angles);
  if (lengths.Length() > 0) out.file_unit = lengths.First().ToCString();
  SinkProgress indicator(progress, "transfer");
  const bool ok = reader.Transfer(doc.get(), indicator.Start());
  if (indicator.stopped()) throw Stopped{};
  append_checks(reader.ChangeReader().WS()->TransferReader()->LastCheckList(), reader.ChangeReader().WS()->Model(), "translation", out.warnings);
  if (!ok) throw std::runtime_error("the STEP file was read but no shape could be translated");
  // External documents the reader tried and could not load (absent, or not STEP).
  using ExternFiles = NCollection_DataMap<TCollection_AsciiString, Handle(STEPCAFControl_ExternFile)>;
  for (ExternFiles::Iterator file(reader.ExternFiles()); file.More(); file.Next()) {
    const Handle(STEPCAFControl_ExternFile)& extern_file = file.Value();
    if (extern_file.IsNull() || extern_file->GetLoadStatus() == IFSelect_RetDone) continue;
    out.missing_references.push_back(rust::String(extern_file->GetName()->ToCString()));
  }
  // Metadata is a report on the parts: a file whose properties OCCT cannot walk still imports.
  try {
    read.products = step_product_metadata(reader, doc.get());
  } catch (const Standard_Failure& e) {
    out.warnings.push_back(rust::String::lossy("product metadata could not be read: " + failure_message(e)));
  }
  lap("transfer");
  return read;
}

// A file of our own for readers that take only a path (OCCT's IGES reader has no stream
// input); removed when done.
class TempFile {
 public:
  TempFile(rust::Slice<const uint8_t> data, const std::string& suffix) {
    static std::atomic<unsigned> counter{0};
    path_ = (std::filesystem::temp_directory_path() /
             ("cadmesh-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + suffix))
                .string();
    std::ofstream file(path_, std::ios::binary);
    file.write(reinterpret_cast<const char*>(data.data()), static_cast<std::streamsize>(data.size()));
    if (!file) throw std::runtime_error("cannot write a temporary copy of the file to " + path_);
  }
  ~TempFile() {
    std::error_code ignored;
    std::filesystem::remove(path_, ignored);
  }
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

Read read_iges_into(const ScopedDocument& doc, rust::Slice<const uint8_t> data, const ProgressSink& progress,
                    XDocument& out, const Lap& lap) {
  IGESCAFControl_Reader reader;
  reader.SetColorMode(Standard_True);
  reader.SetNameMode(Standard_True);
  reader.SetLayerMode(Standard_True);
  progress.report(0.0, "parse");
  const TempFile copy(data, ".igs");
  const IFSelect_ReturnStatus status = reader.ReadFile(copy.path().c_str());
  if (status != IFSelect_RetDone) {
    throw std::runtime_error("the IGES reader could not parse the file (status " + std::to_string(status) + ")");
  }
  if (progress.should_stop()) throw Stopped{};
  append_checks(reader.WS()->ModelCheckList(), reader.WS()->Model(), "reading", out.warnings);
  lap("parse");
  Read read;
  Handle(IGESData_IGESModel) model = Handle(IGESData_IGESModel)::DownCast(reader.WS()->Model());
  if (!model.IsNull()) {
    const IGESData_GlobalSection& global = model->GlobalSection();
    // The file's resolution, in its own unit; the document's unit is set from the same section.
    if (global.Resolution() > 0.0) read.precision = std::max(global.Resolution() * global.UnitValue() / 0.001, 1e-7);
    if (global.UnitName()) out.file_unit = global.UnitName()->ToCString();
  }
  SinkProgress indicator(progress, "transfer");
  const bool ok = reader.Transfer(doc.get(), indicator.Start());
  if (indicator.stopped()) throw Stopped{};
  append_checks(reader.WS()->TransferReader()->LastCheckList(), reader.WS()->Model(), "translation", out.warnings);
  if (!ok) throw std::runtime_error("the IGES file was read but no shape could be translated");
  lap("transfer");
  return read;
}

Read read_brep_into(const ScopedDocument& doc, rust::Slice<const uint8_t> data, const std::string& name,
                    const ProgressSink& progress, const Lap& lap) {
  progress.report(0.0, "parse");
  MemoryBuf buf(data.data(), data.size());
  std::istream in(&buf);
  TopoDS_Shape shape;
  BRep_Builder builder;
  BRepTools::Read(shape, in, builder);
  if (shape.IsNull()) throw std::runtime_error("the BREP reader found no shape in the file");
  if (progress.should_stop()) throw Stopped{};
  // One part, named after the file; BREP carries no names, colours or units (OCCT writes
  // millimetres by convention).
  Handle(XCAFDoc_ShapeTool) shapes = XCAFDoc_DocumentTool::ShapeTool(doc.get()->Main());
  const TDF_Label label = shapes->AddShape(shape, Standard_False);
  std::string stem = name.substr(0, name.rfind('.'));
  if (stem.empty()) stem = name;
  TDataStd_Name::Set(label, TCollection_ExtendedString(stem.c_str(), Standard_True));
  XCAFDoc_DocumentTool::SetLengthUnit(doc.get(), 0.001);
  lap("parse");
  return Read{};
}

}  // namespace

static XDocument import_step(rust::Slice<const uint8_t> data, rust::Str file_name, rust::Str directory,
                             const ProgressSink& progress) {
  const CadFormat format = detect_format(data);
  const char* what = format == CadFormat::Iges ? "IGES import" : format == CadFormat::Brep ? "BREP import" : "STEP import";
  return guarded(what, [&]() {
    // The translators keep their settings in process-wide statics: one reader at a time.
    std::lock_guard<std::mutex> one_reader(step_reader_mutex());
    const std::string name(file_name);
    XDocument out;
    out.stopped = false;
    auto t0 = std::chrono::steady_clock::now();
    const Lap lap = [&](const char* phase) {
      const auto t = std::chrono::steady_clock::now();
      out.phases.push_back(rust::String(phase));
      out.phase_seconds.push_back(std::chrono::duration<double>(t - t0).count());
      t0 = t;
    };
    ScopedDocument doc;
    Read read;
    switch (format) {
      case CadFormat::Step: read = read_step_into(doc, data, name, std::string(directory), progress, out, lap); break;
      case CadFormat::Iges: read = read_iges_into(doc, data, progress, out, lap); break;
      case CadFormat::Brep: read = read_brep_into(doc, data, name, progress, lap); break;
    }
    Standard_Real unit = 0.001;
    if (!XCAFDoc_DocumentTool::GetLengthUnit(doc.get(), unit, UnitsMethods_LengthUnit_Meter)) unit = 0.001;
    out.unit_to_meter = unit;

    progress.report(0.0, "walk");
    Walker walker(doc.get(), out, progress, read.products);
    walker.run();
    progress.report(0.0, "describe");
    lap("walk");
    walker.describe_prototypes(read.precision);
    lap("describe");
    return out;
  });
}

}  // namespace cadmesh
