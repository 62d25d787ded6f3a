//! The one small boundary between the engine and a geometry kernel.
//!
//! The engine needs three things from OCCT: read STEP bytes into a flat document, and
//! triangulate one prototype's B-rep. [`Kernel`] is that contract. The OCCT bridge implements it
//! in-process (the embedded CLI, each worker process); the daemon's worker pool implements it
//! across a process boundary, so a crash in OCCT fails one request instead of the service.
//!
//! **Invariant**: everything here is plain data, in the kernel's model units (what the STEP
//! reader converted the file to; [`ImportedDocument::unit_to_meter`] says how long one is).

use crate::progress::Progress;
pub use crate::source::Reference;

/// A geometry kernel: STEP in, flat assembly data and per-face triangulations out.
pub trait Kernel: Send + Sync {
    /// Reads STEP data (already decompressed). `file_name` is for messages; `references` are
    /// the files a multi-file assembly refers to, by the names it gives them (the kernel finds
    /// them there and nowhere else).
    fn read_step(
        &self,
        data: &[u8],
        file_name: &str,
        references: &[Reference],
        progress: &Progress,
    ) -> Result<ImportedDocument, KernelError>;

    /// Decodes one prototype's B-rep (as stored in [`ImportedPrototype::brep`]) and triangulates
    /// every face.
    fn tessellate(
        &self,
        brep: &[u8],
        params: &KernelMeshParams,
        progress: &Progress,
    ) -> Result<RawPartMesh, KernelError>;

    /// The kernel's name and version, e.g. "OCCT 7.8.1", for logs and `inspect`.
    fn version(&self) -> String;

    /// How many [`Kernel::read_step`] calls it runs at once, each on its own core: a file
    /// split into parts ([`crate::split`]) is read that many parts at a time. One for a kernel
    /// that reads in the caller's process (OCCT's readers share global state).
    fn concurrent_reads(&self) -> usize {
        1
    }

    /// A reader for the parts of one file, read one after another ([`crate::split`] takes
    /// one per concurrent read). A kernel may serve them from one process where it gives each
    /// whole file a process of its own: the parts of one file share the fate of the file, as
    /// they do when it is read whole. By default each part is a [`Kernel::read_step`].
    fn part_reader(&self) -> Box<dyn PartReader + '_> {
        Box::new(ReadEach(self))
    }
}

/// Reads the parts of one file: see [`Kernel::part_reader`].
pub trait PartReader {
    /// Reads one part's self-contained STEP document (already decompressed); `file_name` is
    /// for messages.
    fn read(
        &mut self,
        data: &[u8],
        file_name: &str,
        progress: &Progress,
    ) -> Result<ImportedDocument, KernelError>;
}

/// The default [`PartReader`]: every part a read of its own.
struct ReadEach<'a, K: Kernel + ?Sized>(&'a K);

impl<K: Kernel + ?Sized> PartReader for ReadEach<'_, K> {
    fn read(
        &mut self,
        data: &[u8],
        file_name: &str,
        progress: &Progress,
    ) -> Result<ImportedDocument, KernelError> {
        self.0.read_step(data, file_name, &[], progress)
    }
}

/// A kernel failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KernelError {
    /// The kernel raised an error; the message is its own.
    #[error("{0}")]
    Failed(String),
    /// The process doing the work died (a crash in the kernel): the same input may fare
    /// better on another attempt, unlike a file the kernel refuses.
    #[error("{0}")]
    Crashed(String),
    /// The caller cancelled the work.
    #[error("cancelled")]
    Cancelled,
    /// The work overran its time budget.
    #[error("time budget exceeded")]
    TimedOut,
    /// The process doing the work grew past its memory limit and was stopped.
    #[error("the worker grew past its memory limit of {limit_mb} MB (at {used_mb} MB); the file or tolerance needs more memory than the daemon allows")]
    OutOfMemory {
        /// The limit, MB.
        limit_mb: u64,
        /// What it had reached when stopped, MB.
        used_mb: u64,
    },
}

/// An RGBA colour as the STEP file states it: sRGB components in 0..=1, alpha 1 = opaque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Srgba(pub [f32; 4]);

/// One occurrence in the expanded assembly tree.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedNode {
    /// Index of the parent in [`ImportedDocument::nodes`]; parents come before children.
    pub parent: Option<usize>,
    /// The product's name, UTF-16 code units as the kernel decoded them (bytes ≤ 0xFF are raw
    /// file bytes; see [`crate::names`]).
    pub name: Vec<u16>,
    /// The occurrence's own name (STEP's NAUO), same encoding; empty for roots.
    pub instance_name: Vec<u16>,
    /// Placement relative to the parent: 3x4 row-major (rotation | translation), model units.
    pub transform: [f64; 12],
    /// The part this occurrence places, `None` for an assembly.
    pub prototype: Option<usize>,
    /// A colour set on the occurrence or the assembly, index into [`ImportedDocument::colors`].
    pub color: Option<usize>,
    /// The kernel's label of the referred shape (XCAF entry, e.g. "0:1:1:3"), for messages.
    pub entry: String,
    /// An assembly's product data, attributes and layers, as [`ImportedPrototype::metadata`]
    /// (a part's are on its prototype).
    pub metadata: Vec<(Vec<u16>, Vec<u16>)>,
}

/// One distinct part shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedPrototype {
    /// Product name, encoded as [`ImportedNode::name`].
    pub name: Vec<u16>,
    /// The kernel's label, for messages.
    pub entry: String,
    /// The exact B-rep in the kernel's own serialization (OCCT: BinTools).
    pub brep: Vec<u8>,
    /// Colour of the whole part.
    pub color: Option<usize>,
    /// Per B-rep face (kernel order, the same order [`RawPartMesh::faces`] uses), its own colour.
    pub face_colors: Vec<Option<usize>>,
    /// Geometric description, for sizing tolerances and matching identical parts.
    pub shape: ShapeSummary,
    /// Product data, attributes, layers, validation properties: (key, value), encoded as
    /// [`ImportedNode::name`].
    pub metadata: Vec<(Vec<u16>, Vec<u16>)>,
}

/// Counts, mass properties and bounds of a part, in model units. Area, volume and moments come
/// from a coarse triangulation (chord 1 % of the part's size): consistent between identical
/// parts, and a few percent short of the exact values on small curved solids.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShapeSummary {
    /// Faces per surface type, indexed by [`SurfaceType`] as u8.
    pub surface_types: [u32; 11],
    /// Solids in the shape.
    pub solids: u32,
    /// Shells in the shape.
    pub shells: u32,
    /// Distinct edges.
    pub edges: u32,
    /// Total surface area.
    pub area: f64,
    /// Area of the faces that are not planes.
    pub curved_area: f64,
    /// Volume of the solids (0 for surface models).
    pub volume: f64,
    /// Principal moments of inertia, ascending.
    pub moments: [f64; 3],
    /// Bounds: min xyz then max xyz.
    pub bbox: [f64; 6],
}

impl ShapeSummary {
    /// Number of B-rep faces.
    pub fn faces(&self) -> u32 {
        self.surface_types.iter().sum()
    }

    /// Length of the bounding box diagonal: the part's size for relative tolerances.
    pub fn diagonal(&self) -> f64 {
        let b = &self.bbox;
        ((b[3] - b[0]).powi(2) + (b[4] - b[1]).powi(2) + (b[5] - b[2]).powi(2)).sqrt()
    }
}

/// The flat result of reading one STEP file.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedDocument {
    /// Expanded tree in depth-first order.
    pub nodes: Vec<ImportedNode>,
    /// Distinct part shapes.
    pub prototypes: Vec<ImportedPrototype>,
    /// The colour table.
    pub colors: Vec<Srgba>,
    /// Metres per model unit.
    pub unit_to_meter: f64,
    /// The length unit the file declares (e.g. "MM"), empty when unknown.
    pub file_unit: String,
    /// Translation messages worth showing a user.
    pub warnings: Vec<String>,
    /// External documents the file names that the kernel could not load (absent, or not STEP).
    pub missing_references: Vec<String>,
    /// Wall time of the kernel's phases, in seconds, in order (for logs and benchmarks).
    pub phases: Vec<(String, f64)>,
}

/// Parameters handed to the kernel's mesher, already resolved to absolute values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KernelMeshParams {
    /// Chord deflection, model units.
    pub deflection: f64,
    /// Angular deflection, radians.
    pub angle: f64,
    /// Smallest element edge, model units; 0 lets the kernel choose.
    pub min_size: f64,
    /// Largest triangle edge, model units; 0 for none.
    pub max_edge: f64,
    /// Planar faces triangulated from their boundary nodes alone.
    pub planar_minimal: bool,
    /// Mesh faces on several threads.
    pub parallel: bool,
    /// Also measure every face against its surface ([`RawPartMesh::checks`]).
    pub measure: bool,
    /// With `measure`: make each face measured over the chord tolerance finer alone, its
    /// boundary nodes kept (so it still welds), until it is within.
    pub refine_faces: bool,
}

/// Surface types of B-rep faces, numbered as OCCT's `GeomAbs_SurfaceType`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum SurfaceType {
    Plane = 0,
    Cylinder,
    Cone,
    Sphere,
    Torus,
    Bezier,
    BSpline,
    Revolution,
    Extrusion,
    Offset,
    Other,
}

impl SurfaceType {
    /// All types, in numbering order.
    pub const ALL: [SurfaceType; 11] = [
        SurfaceType::Plane,
        SurfaceType::Cylinder,
        SurfaceType::Cone,
        SurfaceType::Sphere,
        SurfaceType::Torus,
        SurfaceType::Bezier,
        SurfaceType::BSpline,
        SurfaceType::Revolution,
        SurfaceType::Extrusion,
        SurfaceType::Offset,
        SurfaceType::Other,
    ];

    /// The type numbered `n`, [`SurfaceType::Other`] when out of range.
    pub fn from_u8(n: u8) -> SurfaceType {
        SurfaceType::ALL
            .get(n as usize)
            .copied()
            .unwrap_or(SurfaceType::Other)
    }

    /// Lower-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            SurfaceType::Plane => "plane",
            SurfaceType::Cylinder => "cylinder",
            SurfaceType::Cone => "cone",
            SurfaceType::Sphere => "sphere",
            SurfaceType::Torus => "torus",
            SurfaceType::Bezier => "bezier",
            SurfaceType::BSpline => "bspline",
            SurfaceType::Revolution => "revolution",
            SurfaceType::Extrusion => "extrusion",
            SurfaceType::Offset => "offset",
            SurfaceType::Other => "other",
        }
    }
}

pub use cadmesh_geometry::raw::{FaceCheck, RawEdgeNodes, RawFace, RawPartMesh};
