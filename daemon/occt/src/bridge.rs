//! The cxx bridge: plain structs that cross the boundary in one call each, and the C++ entry
//! points. Nothing here is public outside the crate; `lib.rs` wraps it in safe functions.

use crate::fill::triangulate_uv;
use crate::progress::ProgressSink;

#[cxx::bridge(namespace = "cadmesh")]
pub(crate) mod ffi {
    /// An RGBA colour as the STEP file states it (sRGB, 0..1).
    #[derive(Debug, Clone, Copy)]
    struct XColor {
        r: f32,
        g: f32,
        b: f32,
        a: f32,
    }

    /// One node of the expanded assembly tree (one occurrence).
    #[derive(Debug, Clone)]
    struct XNode {
        /// Index of the parent node, -1 for a root.
        parent: i32,
        /// The product's name (of the referred shape), UTF-16 as OCCT decoded it.
        name: Vec<u16>,
        /// The occurrence's own name (NAUO), UTF-16; empty for a root.
        instance_name: Vec<u16>,
        /// Location relative to the parent: a 3x4 row-major matrix (rotation | translation).
        transform: [f64; 12],
        /// Index into `XDocument::prototypes`, -1 for an assembly node.
        prototype: i32,
        /// Colour set on this occurrence or on its assembly label, -1 for none.
        color: i32,
        /// The XCAF label entry of the referred shape (e.g. "0:1:1:3"), for messages.
        entry: String,
        /// An assembly's product data, attributes and layers (`metadata.cpp`); a part's are on
        /// its prototype.
        metadata: Vec<XMetadata>,
    }

    /// One distinct part shape, shared by all its occurrences.
    #[derive(Debug, Clone)]
    struct XPrototype {
        name: Vec<u16>,
        entry: String,
        /// The exact B-rep, serialized by BinTools.
        brep: Vec<u8>,
        /// Colour of the whole part, -1 for none.
        color: i32,
        /// Per face (in `TopExp::MapShapes(FACE)` order), its own colour or -1.
        face_colors: Vec<i32>,
        /// Faces per `GeomAbs_SurfaceType` (Plane .. OtherSurface, 11 entries).
        surface_types: [u32; 11],
        solids: u32,
        shells: u32,
        edges: u32,
        area: f64,
        /// Area of the faces that are not planes: what drives the triangle count.
        curved_area: f64,
        volume: f64,
        /// Principal moments of inertia of the volume (or of the surface when it has none), sorted.
        moments: [f64; 3],
        /// Axis-aligned bounds: min xyz, max xyz. All zero for an empty shape.
        bbox: [f64; 6],
        /// Product data, attributes, layers and validation properties (`metadata.cpp`).
        metadata: Vec<XMetadata>,
    }

    /// One metadata entry, as the file's bytes (one u16 per byte, as names; layer names as
    /// UTF-16).
    #[derive(Debug, Clone)]
    struct XMetadata {
        key: Vec<u16>,
        value: Vec<u16>,
    }

    #[derive(Debug, Clone)]
    struct XDocument {
        nodes: Vec<XNode>,
        prototypes: Vec<XPrototype>,
        colors: Vec<XColor>,
        /// Metres per unit of the geometry as OCCT delivers it.
        unit_to_meter: f64,
        /// The length unit the file declares, as named by OCCT (e.g. "MM", "INCH").
        file_unit: String,
        /// Messages from the translation that a user may want to see.
        warnings: Vec<String>,
        /// External documents a multi-file assembly names that could not be loaded.
        missing_references: Vec<String>,
        /// Wall time of each phase (parse, transfer, walk, describe), for benchmarks and logs.
        phases: Vec<String>,
        phase_seconds: Vec<f64>,
        /// The progress said stop (cancelled or out of time) and the import stopped: nothing
        /// else here is meaningful.
        stopped: bool,
    }

    #[derive(Debug, Clone, Copy)]
    struct XMeshParams {
        /// Chord (linear) deflection in model units.
        deflection: f64,
        /// Angular deflection in radians.
        angle: f64,
        /// Smallest element size in model units; 0 lets OCCT choose.
        min_size: f64,
        /// Largest triangle edge in model units; 0 for none (then every face is triangulated by
        /// `fill.cpp`, BRepMesh having no such bound).
        max_edge: f64,
        /// Planar faces from their boundary nodes alone (`fill.cpp`).
        planar_minimal: bool,
        parallel: bool,
        /// Measure each face's chord error and normal deviation against its surface.
        measure: bool,
        /// With `measure`: split the inside edges of each face measured over the chord
        /// tolerance until it is within (`subdivide.cpp`), its boundary nodes kept.
        refine_faces: bool,
    }

    /// The triangulation of one B-rep face, in the part's frame.
    #[derive(Debug, Clone, Default)]
    struct XFaceMesh {
        /// `GeomAbs_SurfaceType` of the face.
        surface_type: u8,
        /// True when the face is oriented `TopAbs_REVERSED` in the shape (triangles already flipped).
        reversed: bool,
        /// xyz per node.
        positions: Vec<f64>,
        /// Unit normal per node, pointing out of the material.
        normals: Vec<f32>,
        /// The surface's (u, v) per node.
        uvs: Vec<f64>,
        /// Node indices, three per triangle, counter-clockwise seen from outside.
        triangles: Vec<u32>,
    }

    /// The nodes of one edge's discretization within one face's triangulation.
    #[derive(Debug, Clone)]
    struct XEdgeNodes {
        face: u32,
        /// Index of the edge in `TopExp::MapShapes(EDGE)` order.
        edge: u32,
        degenerated: bool,
        /// Node indices into that face's arrays, along the edge.
        nodes: Vec<u32>,
    }

    #[derive(Debug, Clone)]
    struct XPartMesh {
        faces: Vec<XFaceMesh>,
        edges: Vec<XEdgeNodes>,
        /// Faces without triangles: BRepMesh gave none and the fallback (`fill.cpp`) could not
        /// make them either.
        failed_faces: u32,
        /// Faces BRepMesh gave no triangles for that the fallback triangulated.
        filled_faces: u32,
        /// Faces without triangles that need none: slivers whose boundary nodes run out and
        /// back along themselves, so the neighbours meet across them, no wider than the chord
        /// tolerance (measured; `fill.cpp`). Not in `failed_faces`.
        collapsed_faces: u32,
        /// Faces whose BRepMesh triangles folded over the surface (a normal more than 90° off
        /// the surface's, or no area) that the fallback triangulated again, with fewer folds.
        unfolded_faces: u32,
        /// With `measure`, per face: the largest distance from its triangles to its surface
        /// (model units) and the largest angle between a triangle's and the surface's normal
        /// (degrees); -1 for a face without triangles. Empty without `measure`.
        chord_errors: Vec<f64>,
        normal_deviations: Vec<f64>,
        /// The progress said stop (cancelled or out of time) and meshing stopped: nothing else
        /// here is meaningful.
        stopped: bool,
    }

    /// One part of a generated fixture assembly.
    #[derive(Debug, Clone)]
    struct XFixturePart {
        /// Which generated solid: "plate", "filleted_block", "cross_pin", "screw".
        shape: String,
        name: String,
        color: XColor,
        /// Colour of one face (the largest planar top face), alpha 0 for none.
        face_color: XColor,
    }

    /// One placed instance of a fixture part (index into the parts), under an optional group.
    #[derive(Debug, Clone)]
    struct XFixtureInstance {
        part: u32,
        /// Index of the sub-assembly it belongs to, -1 for the root.
        group: i32,
        translation: [f64; 3],
        /// Rotation about Z in degrees.
        rotation_z: f64,
    }

    /// A triangulation in a face's parameter plane (`fill.rs`).
    #[derive(Debug, Clone, Default)]
    struct XUvTriangulation {
        /// (u, v) per point: the ones asked for, in their order, then any refinement added.
        points: Vec<f64>,
        /// Point indices, three per triangle, counter-clockwise in (u, v).
        triangles: Vec<u32>,
    }

    extern "Rust" {
        type ProgressSink;
        fn report(self: &ProgressSink, position: f64, phase: &str);
        fn should_stop(self: &ProgressSink) -> bool;

        /// See `fill::triangulate_uv`.
        fn triangulate_uv(
            points: &[f64],
            loop_ends: &[u32],
            refine_angle_deg: f64,
            max_area: f64,
            max_added: u32,
        ) -> Result<XUvTriangulation>;
    }

    unsafe extern "C++" {
        include!("bridge.hpp");

        fn occt_version() -> String;

        /// Reads STEP data (already decompressed) into a flat document; the files a multi-file
        /// assembly refers to are looked for in `directory`.
        fn read_step(
            data: &[u8],
            file_name: &str,
            directory: &str,
            progress: &ProgressSink,
        ) -> Result<XDocument>;

        /// A decoded B-rep.
        type XShape;

        /// Decodes BinTools bytes into a shape.
        fn decode_brep(brep: &[u8]) -> Result<UniquePtr<XShape>>;

        /// Triangulates every face of `shape` (any earlier triangulation is discarded first).
        fn tessellate_shape(
            shape: Pin<&mut XShape>,
            params: &XMeshParams,
            progress: &ProgressSink,
        ) -> Result<XPartMesh>;

        /// Writes a named, coloured STEP assembly of generated solids (for fixtures).
        fn write_fixture_step(
            path: &str,
            assembly_name: &str,
            group_names: &Vec<String>,
            parts: &Vec<XFixturePart>,
            instances: &Vec<XFixtureInstance>,
        ) -> Result<()>;

        /// Writes a large plant of `parts` distinct parts of `bodies` solids each, with
        /// `fasteners` screws per part (the large-file benchmark's input).
        fn write_large_step(path: &str, parts: u32, bodies: u32, fasteners: u32) -> Result<()>;
    }
}

// SAFETY: an `XShape` owns its TopoDS_Shape exclusively (decoded fresh, never shared with
// another shape), and OCCT's handles count references atomically, so moving one to another
// thread is sound. It is not `Sync`: the cache hands each shape to one request at a time.
unsafe impl Send for ffi::XShape {}
