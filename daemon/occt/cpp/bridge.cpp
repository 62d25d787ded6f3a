#include "bridge.hpp"
#include <Standard_Version.hxx>
namespace cadmesh {
rust::String occt_version() { return rust::String(OCC_VERSION_COMPLETE); }
}
