"""The yardstick: OpenCascade's own Python binding (cadquery-ocp) reads, translates and
tessellates a STEP file the way cadmesh does by default (XCAF with colours, names and layers;
every part meshed at a chord of 0.2 % of its bounding-box diagonal and 20 degrees, in parallel),
and prints the time and peak memory of each phase as JSON."""
import json
import math
import resource
import sys
import time

from OCP.BRep import BRep_Tool
from OCP.BRepBndLib import BRepBndLib
from OCP.BRepMesh import BRepMesh_IncrementalMesh
from OCP.Bnd import Bnd_Box
from OCP.STEPCAFControl import STEPCAFControl_Reader
from OCP.TCollection import TCollection_ExtendedString
from OCP.TDocStd import TDocStd_Document
from OCP.TopAbs import TopAbs_FACE
from OCP.TopExp import TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import TopoDS
from OCP.XCAFApp import XCAFApp_Application
from OCP.XCAFDoc import XCAFDoc_DocumentTool, XCAFDoc_ShapeTool

try:  # the module the sequence types live in moved between OCP releases
    from OCP.OCP.collections import Sequence_TDF_Label as LabelSequence
except ImportError:
    from OCP.TDF import TDF_LabelSequence as LabelSequence


# The downcast is a static method: `Face_s` in OCP 7.8's bindings, `Face` in OCP 8's.
AS_FACE = getattr(TopoDS, "Face_s", None) or TopoDS.Face


def peak_bytes():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def main(path, relative, angle_deg):
    out = {}
    app = XCAFApp_Application.GetApplication_s()
    doc = TDocStd_Document(TCollection_ExtendedString("MDTV-XCAF"))
    app.InitDocument(doc)
    reader = STEPCAFControl_Reader()
    reader.SetColorMode(True)
    reader.SetNameMode(True)
    reader.SetLayerMode(True)

    t = time.perf_counter()
    reader.ReadFile(path)
    out["read"] = {"seconds": time.perf_counter() - t, "peak_rss_bytes": peak_bytes()}
    t = time.perf_counter()
    reader.Transfer(doc)
    out["transfer"] = {"seconds": time.perf_counter() - t, "peak_rss_bytes": peak_bytes()}

    tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    labels = LabelSequence()
    tool.GetShapes(labels)
    shapes = []
    for i in range(1, labels.Length() + 1):
        label = labels.Value(i)
        if XCAFDoc_ShapeTool.IsSimpleShape_s(label) and not XCAFDoc_ShapeTool.IsAssembly_s(label):
            shapes.append(XCAFDoc_ShapeTool.GetShape_s(label))

    t = time.perf_counter()
    triangles = 0
    for shape in shapes:
        box = Bnd_Box()
        BRepBndLib.Add_s(shape, box, False)
        if box.IsVoid():
            continue
        deflection = max(relative * math.sqrt(box.SquareExtent()), 1e-7)
        BRepMesh_IncrementalMesh(shape, deflection, False, math.radians(angle_deg), True)
        explorer = TopExp_Explorer(shape, TopAbs_FACE)
        while explorer.More():
            loc = TopLoc_Location()
            tri = BRep_Tool.Triangulation_s(AS_FACE(explorer.Current()), loc)
            if tri is not None:
                triangles += tri.NbTriangles()
            explorer.Next()
    out["tessellate"] = {"seconds": time.perf_counter() - t, "peak_rss_bytes": peak_bytes()}
    out["parts"] = len(shapes)
    out["triangles_per_part_sum"] = triangles
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), float(sys.argv[3]))
