#include "metadata.hpp"
#include "common.hpp"

#include <BRepBndLib.hxx>
#include <BRepGProp.hxx>
#include <Bnd_Box.hxx>
#include <GProp_GProps.hxx>
#include <Interface_EntityIterator.hxx>
#include <Interface_Graph.hxx>
#include <StepBasic_MeasureValueMember.hxx>
#include <StepBasic_MeasureWithUnit.hxx>
#include <StepBasic_Product.hxx>
#include <StepBasic_ProductDefinition.hxx>
#include <StepBasic_ProductDefinitionFormation.hxx>
#include <StepGeom_CartesianPoint.hxx>
#include <StepRepr_DescriptiveRepresentationItem.hxx>
#include <StepRepr_MakeFromUsageOption.hxx>
#include <StepRepr_MeasureRepresentationItem.hxx>
#include <StepRepr_ProductDefinitionShape.hxx>
#include <StepRepr_PropertyDefinition.hxx>
#include <StepRepr_PropertyDefinitionRepresentation.hxx>
#include <StepRepr_Representation.hxx>
#include <StepRepr_RepresentationItem.hxx>
#include <StepRepr_ShapeAspect.hxx>
#include <TCollection_HAsciiString.hxx>
#include <TColStd_HSequenceOfExtendedString.hxx>
#include <TDF_LabelSequence.hxx>
#include <TDF_Tool.hxx>
#include <Transfer_TransientProcess.hxx>
#include <TransferBRep.hxx>
#include <XCAFDoc_Area.hxx>
#include <XCAFDoc_Centroid.hxx>
#include <XCAFDoc_DocumentTool.hxx>
#include <XCAFDoc_LayerTool.hxx>
#include <XCAFDoc_ShapeTool.hxx>
#include <XCAFDoc_Volume.hxx>
#include <XSControl_TransferReader.hxx>
#include <XSControl_WorkSession.hxx>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

namespace cadmesh {
namespace {

std::vector<uint16_t> bytes(const char* text) {
  std::vector<uint16_t> out;
  for (const char* c = text; c && *c; ++c) out.push_back(static_cast<unsigned char>(*c));
  return out;
}

std::vector<uint16_t> bytes(const Handle(TCollection_HAsciiString) & text) {
  return text.IsNull() ? std::vector<uint16_t>{} : bytes(text->ToCString());
}

std::vector<uint16_t> extended(const TCollection_ExtendedString& text) {
  const rust::Vec<uint16_t> units = utf16(text);
  return std::vector<uint16_t>(units.begin(), units.end());
}

std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

// Properties whose values are geometry the translator converts itself (validation properties,
// read into XCAFDoc_Volume/Area/Centroid): their raw items are in the file's units and left out.
bool is_validation(const Handle(StepRepr_PropertyDefinition) & property) {
  if (property->Name().IsNull()) return false;
  // "geometric validation property", also spelt with underscores; "tessellated validation
  // property" (AP242).
  TCollection_AsciiString name = property->Name()->String();
  name.LowerCase();
  return name.Search("validation") > 0;
}

// The items of every representation of `property`: a descriptive item is name = text, a
// measure is name = number, a point name = "x y z"; a "material name" representation's items
// name the material.
void add_property(const Interface_Graph& graph, const Handle(StepRepr_PropertyDefinition) & property,
                  std::vector<MetadataEntry>& out) {
  if (is_validation(property)) return;
  for (Interface_EntityIterator it = graph.Sharings(property); it.More(); it.Next()) {
    Handle(StepRepr_PropertyDefinitionRepresentation) link =
        Handle(StepRepr_PropertyDefinitionRepresentation)::DownCast(it.Value());
    if (link.IsNull() || link->UsedRepresentation().IsNull()) continue;
    const Handle(StepRepr_Representation) rep = link->UsedRepresentation();
    if (rep->Items().IsNull()) continue;
    const bool material = !rep->Name().IsNull() && rep->Name()->String().IsEqual("material name");
    for (int k = 1; k <= rep->NbItems(); ++k) {
      const Handle(StepRepr_RepresentationItem) item = rep->ItemsValue(k);
      if (item.IsNull()) continue;
      std::vector<uint16_t> key = bytes(item->Name());
      if (material) {
        out.emplace_back(bytes("material"), key);
        continue;
      }
      if (key.empty()) continue;
      if (auto text = Handle(StepRepr_DescriptiveRepresentationItem)::DownCast(item); !text.IsNull()) {
        out.emplace_back(key, bytes(text->Description()));
      } else if (auto measure = Handle(StepRepr_MeasureRepresentationItem)::DownCast(item);
                 !measure.IsNull() && !measure->Measure().IsNull()) {
        out.emplace_back(key, bytes(number(measure->Measure()->ValueComponent()).c_str()));
      } else if (auto point = Handle(StepGeom_CartesianPoint)::DownCast(item); !point.IsNull()) {
        std::string xyz;
        for (int c = 1; c <= point->NbCoordinates(); ++c) xyz += (c > 1 ? " " : "") + number(point->CoordinatesValue(c));
        out.emplace_back(key, bytes(xyz.c_str()));
      }
    }
  }
}

// Properties of a product definition, directly or through its shape (AP214 and AP242 attach
// user-defined attributes to either).
void add_properties(const Interface_Graph& graph, const Handle(StepBasic_ProductDefinition) & definition,
                    std::vector<MetadataEntry>& out) {
  for (Interface_EntityIterator it = graph.Sharings(definition); it.More(); it.Next()) {
    Handle(StepRepr_PropertyDefinition) property = Handle(StepRepr_PropertyDefinition)::DownCast(it.Value());
    if (property.IsNull()) continue;
    if (property->IsKind(STANDARD_TYPE(StepRepr_ProductDefinitionShape))) {
      for (Interface_EntityIterator s = graph.Sharings(property); s.More(); s.Next()) {
        Handle(StepRepr_PropertyDefinition) of_shape = Handle(StepRepr_PropertyDefinition)::DownCast(s.Value());
        if (!of_shape.IsNull() && !of_shape->IsKind(STANDARD_TYPE(StepRepr_ProductDefinitionShape))) {
          add_property(graph, of_shape, out);
        }
        // A property of one of the shape's aspects (Creo states each body's material so).
        if (auto aspect = Handle(StepRepr_ShapeAspect)::DownCast(s.Value()); !aspect.IsNull()) {
          for (Interface_EntityIterator a = graph.Sharings(aspect); a.More(); a.Next()) {
            Handle(StepRepr_PropertyDefinition) of_aspect = Handle(StepRepr_PropertyDefinition)::DownCast(a.Value());
            if (!of_aspect.IsNull()) add_property(graph, of_aspect, out);
          }
        }
      }
      continue;
    }
    add_property(graph, property, out);
  }
}

// The material a part is made from: a MAKE_FROM_USAGE_OPTION whose relating definition is the
// part's and whose related one is the material's, a product of its own with no shape. Its name
// is the part's material unless the part names one itself. Creo writes the part's own
// parameters onto that material definition (bug33569: PTC_COMMON_NAME names the .prt file,
// beside PART_NO, DRAWING_NO, the density), so its user-defined attributes are the part's,
// each unless the part states that key itself. The first option in the file only:
// alternatives are ranked, and the first is the one in use.
void add_make_from(const Interface_Graph& graph, const Handle(StepBasic_ProductDefinition) & definition,
                   std::vector<MetadataEntry>& out) {
  for (Interface_EntityIterator it = graph.Sharings(definition); it.More(); it.Next()) {
    const Handle(StepRepr_MakeFromUsageOption) option = Handle(StepRepr_MakeFromUsageOption)::DownCast(it.Value());
    if (option.IsNull() || option->RelatingProductDefinition() != definition) continue;
    const Handle(StepBasic_ProductDefinition) material = option->RelatedProductDefinition();
    if (material.IsNull()) continue;
    std::vector<uint16_t> name;
    if (!material->Formation().IsNull() && !material->Formation()->OfProduct().IsNull()) {
      const Handle(StepBasic_Product) product = material->Formation()->OfProduct();
      name = bytes(product->Name());
      if (name.empty()) name = bytes(product->Id());
    }
    const std::vector<uint16_t> material_key = bytes("material");
    // Entries with no value say nothing (they are dropped after).
    const auto states = [&](const std::vector<uint16_t>& key) {
      return std::any_of(out.begin(), out.end(),
                         [&](const MetadataEntry& e) { return e.first == key && !e.second.empty(); });
    };
    if (!states(material_key)) out.emplace_back(material_key, name);
    std::vector<MetadataEntry> attributes;
    add_properties(graph, material, attributes);
    for (auto& [key, value] : attributes) {
      if (!states(key)) out.emplace_back(std::move(key), std::move(value));
    }
    return;
  }
}

void layers_of(const Handle(XCAFDoc_LayerTool) & layers, const TDF_Label& label, std::set<TCollection_ExtendedString>& seen,
               std::vector<TCollection_ExtendedString>& ordered) {
  Handle(TColStd_HSequenceOfExtendedString) names = new TColStd_HSequenceOfExtendedString;
  layers->GetLayers(label, names);
  for (int i = 1; i <= names->Length(); ++i) {
    if (seen.insert(names->Value(i)).second) ordered.push_back(names->Value(i));
  }
}

}  // namespace

std::map<std::string, std::vector<MetadataEntry>> step_product_metadata(STEPCAFControl_Reader& reader,
                                                                        const Handle(TDocStd_Document) & doc) {
  std::map<std::string, std::vector<MetadataEntry>> by_entry;
  const Handle(XSControl_WorkSession) ws = reader.ChangeReader().WS();
  if (ws.IsNull() || ws->TransferReader().IsNull()) return by_entry;
  const Handle(Transfer_TransientProcess) process = ws->TransferReader()->TransientProcess();
  if (process.IsNull()) return by_entry;
  const Interface_Graph& graph = ws->Graph();
  const Handle(XCAFDoc_ShapeTool) shapes = XCAFDoc_DocumentTool::ShapeTool(doc->Main());
  // The shape each product definition became, as the XCAF reader itself pairs them.
  for (int i = 1; i <= process->NbMapped(); ++i) {
    const Handle(StepBasic_ProductDefinition) definition =
        Handle(StepBasic_ProductDefinition)::DownCast(process->Mapped(i));
    if (definition.IsNull()) continue;
    const TopoDS_Shape shape = TransferBRep::ShapeResult(process, process->MapItem(i));
    if (shape.IsNull()) continue;
    // The label as the reader itself finds a product's (GetLabelFromPD in
    // STEPCAFControl_Reader.cxx): its own map of shapes to labels, else a search that also
    // finds assemblies and their components' shapes.
    TDF_Label label;
    if (reader.GetShapeLabelMap().IsBound(shape)) label = reader.GetShapeLabelMap().Find(shape);
    if (label.IsNull()) shapes->Search(shape, label, Standard_True, Standard_True, Standard_False);
    if (label.IsNull()) continue;
    TCollection_AsciiString entry;
    TDF_Tool::Entry(label, entry);
    std::vector<MetadataEntry>& out = by_entry[entry.ToCString()];
    if (!out.empty()) continue;
    Handle(StepBasic_Product) product;
    if (!definition->Formation().IsNull()) product = definition->Formation()->OfProduct();
    if (!product.IsNull()) {
      out.emplace_back(bytes("product id"), bytes(product->Id()));
      out.emplace_back(bytes("product name"), bytes(product->Name()));
      out.emplace_back(bytes("product description"), bytes(product->Description()));
    }
    out.emplace_back(bytes("definition description"), bytes(definition->Description()));
    add_properties(graph, definition, out);
    add_make_from(graph, definition, out);
    // Empty values say nothing ("", "NOT SPECIFIED" stays: the file said it).
    std::vector<MetadataEntry> kept;
    for (auto& e : out) {
      if (!e.second.empty()) kept.push_back(std::move(e));
    }
    out = std::move(kept);
  }
  return by_entry;
}

static StatedProperties label_metadata_or_throw(const Handle(TDocStd_Document) & doc, const TDF_Label& label,
                                         std::vector<MetadataEntry>& out);

StatedProperties label_metadata(const Handle(TDocStd_Document) & doc, const TDF_Label& label,
                                std::vector<MetadataEntry>& out) {
  // A report on the part: nothing here may fail its import.
  try {
    return label_metadata_or_throw(doc, label, out);
  } catch (const Standard_Failure&) {
    return StatedProperties{};
  }
}

static StatedProperties label_metadata_or_throw(const Handle(TDocStd_Document) & doc, const TDF_Label& label,
                                         std::vector<MetadataEntry>& out) {
  const Handle(XCAFDoc_LayerTool) layers = XCAFDoc_DocumentTool::LayerTool(doc->Main());
  if (!layers.IsNull()) {
    std::set<TCollection_ExtendedString> seen;
    std::vector<TCollection_ExtendedString> ordered;
    layers_of(layers, label, seen, ordered);
    TDF_LabelSequence subs;
    XCAFDoc_ShapeTool::GetSubShapes(label, subs);
    for (int i = 1; i <= subs.Length(); ++i) layers_of(layers, subs.Value(i), seen, ordered);
    TCollection_ExtendedString joined;
    for (size_t i = 0; i < ordered.size(); ++i) {
      if (i > 0) joined += ", ";
      joined += ordered[i];
    }
    if (!ordered.empty()) out.emplace_back(bytes("layers"), extended(joined));
  }
  // Validation properties, in model units (the translator converted them).
  StatedProperties stated;
  gp_Pnt centroid;
  if (XCAFDoc_Volume::Get(label, stated.volume)) {
    stated.has_volume = true;
    out.emplace_back(bytes("validation volume"), bytes(number(stated.volume).c_str()));
  }
  if (XCAFDoc_Area::Get(label, stated.area)) {
    stated.has_area = true;
    out.emplace_back(bytes("validation area"), bytes(number(stated.area).c_str()));
  }
  if (XCAFDoc_Centroid::Get(label, centroid)) {
    stated.has_centroid = true;
    stated.centroid[0] = centroid.X();
    stated.centroid[1] = centroid.Y();
    stated.centroid[2] = centroid.Z();
    out.emplace_back(bytes("validation centroid"),
                     bytes((number(centroid.X()) + " " + number(centroid.Y()) + " " + number(centroid.Z())).c_str()));
  }
  return stated;
}

MeasuredProperties measure_properties(const TopoDS_Shape& shape) {
  GProp_GProps volume, surface;
  BRepGProp::VolumeProperties(shape, volume);
  BRepGProp::SurfaceProperties(shape, surface);
  MeasuredProperties out;
  out.volume = std::abs(volume.Mass());
  out.area = surface.Mass();
  out.volume_centroid = volume.CentreOfMass();
  out.area_centroid = surface.CentreOfMass();
  BRepBndLib::Add(shape, out.box);
  return out;
}

std::string compare_properties(const StatedProperties& stated, const MeasuredProperties& brep) {
  std::string message;
  auto check = [&](const char* what, double file_value, double brep_value) {
    const double scale = std::max(std::abs(file_value), std::abs(brep_value));
    if (scale > 0.0 && std::abs(file_value - brep_value) > 0.01 * scale) {
      message += std::string(message.empty() ? "" : "; ") + "the file states its " + what + " as " +
                 number(file_value) + ", the B-rep's is " + number(brep_value) + " (" +
                 number(100.0 * std::abs(file_value - brep_value) / scale) + " % apart)";
    }
  };
  if (stated.has_volume) check("volume", stated.volume, brep.volume);
  if (stated.has_area) check("area", stated.area, brep.area);
  if (stated.has_centroid) {
    // A solid's centroid is its volume's; a sheet's, its surface's.
    const gp_Pnt centroid = brep.volume > 0.0 ? brep.volume_centroid : brep.area_centroid;
    const gp_Pnt file(stated.centroid[0], stated.centroid[1], stated.centroid[2]);
    const double size = brep.box.IsVoid() ? 0.0 : std::sqrt(brep.box.SquareExtent());
    const double apart = file.Distance(centroid);
    if (size > 0.0 && apart > 0.01 * size) {
      message += std::string(message.empty() ? "" : "; ") + "the file states its centroid as (" + number(file.X()) +
                 " " + number(file.Y()) + " " + number(file.Z()) + "), the B-rep's is (" + number(centroid.X()) +
                 " " + number(centroid.Y()) + " " + number(centroid.Z()) + "): " + number(apart) + " apart, " +
                 number(100.0 * apart / size) + " % of its size";
    }
  }
  return message;
}

std::string validation_mismatch(const StatedProperties& stated, const TopoDS_Shape& shape) {
  if (!stated.any()) return {};
  return compare_properties(stated, measure_properties(shape));
}

}  // namespace cadmesh
