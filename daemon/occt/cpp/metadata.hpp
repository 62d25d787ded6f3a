// A part's metadata: the STEP product's id, name and description, its user-defined attributes
// and material name, its layers, and the validation properties the file states for it (checked
// against the B-rep).
#pragma once

#include "bridge.hpp"

#include <Bnd_Box.hxx>
#include <STEPCAFControl_Reader.hxx>
#include <TDF_Label.hxx>
#include <TDocStd_Document.hxx>
#include <TopoDS_Shape.hxx>
#include <gp_Pnt.hxx>

#include <map>
#include <string>
#include <utility>
#include <vector>

namespace cadmesh {

// Key and value, as the file's bytes (one u16 per byte of a STEP string, as names are read).
using MetadataEntry = std::pair<std::vector<uint16_t>, std::vector<uint16_t>>;

// Per XCAF label entry (of a part's or an assembly's shape label), what the STEP file says of
// its product, in the order found. Call after the reader's Transfer.
std::map<std::string, std::vector<MetadataEntry>> step_product_metadata(STEPCAFControl_Reader& reader,
                                                                        const Handle(TDocStd_Document) & doc);

// The validation properties a file states for a part, in model units.
struct StatedProperties {
  bool has_volume = false;
  bool has_area = false;
  bool has_centroid = false;
  double volume = 0.0;
  double area = 0.0;
  double centroid[3] = {0.0, 0.0, 0.0};
  bool any() const { return has_volume || has_area || has_centroid; }
};

// A B-rep's properties, measured exactly (after healing): volume and area, the centroids of
// each, and its bounds (its size is their diagonal).
struct MeasuredProperties {
  double volume = 0.0;
  double area = 0.0;
  gp_Pnt volume_centroid;
  gp_Pnt area_centroid;
  Bnd_Box box;
};

MeasuredProperties measure_properties(const TopoDS_Shape& shape);

// How the stated properties differ from the measured ones: a message per volume or area more
// than 1 % apart, and for a centroid more than 1 % of the size (the bounds' diagonal) away
// (the volume's centroid, or the surface's for a sheet); empty when they agree.
std::string compare_properties(const StatedProperties& stated, const MeasuredProperties& brep);

// What the document itself holds on `label`: the layers of the part and of its sub-shapes, and
// validation properties (returned too, for `validation_mismatch`).
StatedProperties label_metadata(const Handle(TDocStd_Document) & doc, const TDF_Label& label,
                                std::vector<MetadataEntry>& out);

// `compare_properties` of `shape` measured (after healing: without the pcurves healing adds,
// the integration goes wrong on some files).
std::string validation_mismatch(const StatedProperties& stated, const TopoDS_Shape& shape);

}  // namespace cadmesh
