// Faces whose boundary doubles back over a full turn, as OCCT's IGES reader builds some
// surfaces of revolution (seen on as1_motor.igs): the circle at one end of the face runs the
// wrong way round, and a "degenerated" edge whose pcurve spans two turns at a v that is no
// pole makes the loop close in (u, v). The face's domain then spans twice the period and
// BRepMesh triangulates across it (triangles up to 76x the chord off the surface; ShapeFix
// leaves such wires as they are). The repair drops the bogus edge, brings every edge's pcurve
// into one period between the face's two seam edges and chains the edges again, turning
// those that ran backwards.
#pragma once

#include <BRepTools_ReShape.hxx>
#include <TopoDS_Shape.hxx>

namespace cadmesh {

// `shape` with every such face repaired (the same edges, so neighbours still share them), the
// replacements recorded in `history`; the number repaired in `repaired`. A face the repair
// cannot make consistent is kept as it is.
TopoDS_Shape repair_doubled_wires(const TopoDS_Shape& shape, const Handle(BRepTools_ReShape)& history,
                                  int& repaired);

}  // namespace cadmesh
