//! Command-line arguments as parsed (clap), and their checked meaning for the engine.

use cadmesh_engine::engine::{ExportOptions, Limits};
use cadmesh_engine::export::structure::{Merge, StructureOptions};
use cadmesh_engine::hidden::{HiddenMode, HiddenOptions};
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::lod::LodChain;
use cadmesh_engine::names::Codepage;
use cadmesh_engine::tessellation::{Chord, PlanarFaces, TessellationParams};
use cadmesh_engine::uv::UvChange;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::time::Duration;

/// Convert STEP assemblies into game-engine meshes (FBX 7.4 binary, glTF 2.0 binary).
///
/// Exit codes: 0 success; 2 bad arguments; 3 the input cannot be used (missing, not STEP, no
/// geometry); 4 the output cannot be written; 5 the conversion failed; 6 the cache failed;
/// 130 interrupted.
/// See [`Cli::read`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReadMode {
    /// Part by part from 4 MB.
    Auto,
    /// Part by part, any size.
    Parts,
    /// Whole.
    Whole,
}

#[derive(Debug, Parser)]
#[command(name = "cadmesh", version, about, long_about = None)]
pub struct Cli {
    /// The cache directory (scenes, B-reps, meshes). Default: $XDG_DATA_HOME/cadmesh.
    #[arg(long, global = true, env = "CADMESH_DATA_DIR", value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Talk to a running cadmeshd (e.g. http://127.0.0.1:50551) instead of working embedded.
    #[arg(long, global = true, env = "CADMESH_SERVER", value_name = "URL")]
    pub server: Option<String>,
    /// Bearer token for --server.
    #[arg(
        long,
        global = true,
        env = "CADMESH_TOKEN",
        value_name = "TOKEN",
        hide_env_values = true
    )]
    pub token: Option<String>,
    /// CA certificate (PEM) that signed the daemon's TLS certificate, for https:// servers
    /// with a private CA or a self-signed certificate.
    #[arg(long, global = true, env = "CADMESH_CA_CERT", value_name = "FILE")]
    pub ca_cert: Option<PathBuf>,
    /// Run OpenCascade in worker processes (one per core), so that a crash or hang on a hostile
    /// file fails that part or file with a message instead of taking the command down.
    #[arg(long, global = true)]
    pub isolate: bool,
    /// How STEP files are translated: `auto` reads a file of 4 MB or more part by part, each
    /// part in a worker process, several at once, when its structure allows; `parts` does so
    /// whatever its size; `whole` always in one translation. Files that cannot be split are
    /// read whole either way; `inspect --json` says under "reader" which way a scene was read
    /// and why. Embedded engine only (the daemon reads as `auto`).
    #[arg(long, global = true, value_enum, default_value_t = ReadMode::Auto)]
    pub read: ReadMode,
    /// Worker processes, for --isolate, for several inputs at once and for reading a file's
    /// parts (default: one per core).
    #[arg(long, global = true, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=256))]
    pub workers: Option<u32>,
    #[command(subcommand)]
    pub command: Command,
}

/// What to do.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Convert a CAD file (STEP .step/.stp, IGES .igs/.iges, OCCT .brep; optionally .gz, told by
    /// content) to .fbx or .glb (chosen by OUT's extension).
    Convert(ConvertArgs),
    /// Show a STEP file's assembly tree, parts, colours and triangle counts.
    Inspect(InspectArgs),
    /// Measure the mesh against the exact surfaces: per part the faces within the chord
    /// tolerance, the largest chord error (sampled inside every triangle and along its
    /// edges) and the largest normal deviation.
    Check(CheckArgs),
    /// Import a STEP file into the cache and mesh it at each part's current parameters.
    Import(ImportCmdArgs),
    /// List the scenes in the cache.
    Scenes(JsonArgs),
    /// Parts, instances, triangles and vertices of a scene at its current parameters.
    Stats(StatsArgs),
    /// Re-tessellate some parts of a scene with new parameters (kept for later exports).
    Retessellate(RetessellateArgs),
    /// A part's UV charts: list them with their quality, merge or split them, repack, draw
    /// the atlas.
    Uv(UvCmdArgs),
    /// What a running cadmeshd is doing (with --server): its scheduler's slots, queues and
    /// waiting times, its cache.
    Status(JsonArgs),
    /// Follow a scene on a running cadmeshd (with --server): every change any client makes
    /// to its parts, one line each (JSON lines with --json), until it is deleted or Ctrl-C.
    Watch(WatchArgs),
    /// Queue conversion jobs on the farm (with --server, a daemon started with --nats): one
    /// job per input, run by the farm nodes; prints the job ids.
    Submit(SubmitArgs),
    /// The farm's jobs and their states (--watch follows them as they change).
    Jobs(JobsArgs),
    /// One job: state, node, attempts, progress, outputs or the reason it failed.
    Job(JobArgs),
    /// Cancel a job: a queued one never runs, a running one stops on its node.
    Cancel(JobArgs),
    /// Download a done job's outputs from the farm's store (jobs submitted without --out).
    Fetch(FetchArgs),
    /// A scene's export profiles: export options saved under a name in the cache, which
    /// `convert --profile`, `submit --profile`, the browser editor and farm jobs reuse.
    Profile(ProfileArgs),
    /// Serve OpenCascade requests on stdin/stdout (started by --isolate and by cadmeshd).
    #[command(hide = true)]
    Worker(WorkerArgs),
}

/// `cadmesh import`.
#[derive(Debug, Args)]
pub struct ImportCmdArgs {
    /// The STEP file.
    pub input: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub import: ImportArgs,
}

/// Commands with only a --json flag.
#[derive(Debug, Args)]
pub struct JsonArgs {
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `cadmesh stats`.
#[derive(Debug, Args)]
pub struct StatsArgs {
    /// The scene id (from `import` or `scenes`).
    pub scene: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `cadmesh profile`.
#[derive(Debug, Args)]
pub struct ProfileArgs {
    #[command(subcommand)]
    pub action: ProfileAction,
}

/// What `cadmesh profile` does.
#[derive(Debug, Subcommand)]
pub enum ProfileAction {
    /// Save the export flags given as profile NAME of SCENE (replacing one of that name).
    Save {
        /// The scene id (from `import` or `scenes`).
        scene: String,
        /// 1 to 64 letters, digits, spaces, `_`, `-` or `.`.
        name: String,
        #[command(flatten)]
        export: ExportArgs,
    },
    /// A scene's profiles and what each does.
    List {
        /// The scene id.
        scene: String,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Remove a profile.
    Delete {
        /// The scene id.
        scene: String,
        /// The profile's name.
        name: String,
    },
}

/// `cadmesh submit`.
#[derive(Debug, Args)]
pub struct SubmitArgs {
    /// STEP files: paths the farm's nodes can read (inside the daemon's allowed directories),
    /// or local files with --upload.
    #[arg(required = true, value_name = "IN")]
    pub inputs: Vec<PathBuf>,
    /// Upload the inputs to the farm's store (no shared filesystem needed).
    #[arg(long)]
    pub upload: bool,
    /// Directory for the outputs on the nodes' storage (inside an allowed directory);
    /// without it the outputs go to the farm's store, for `cadmesh fetch`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Formats, e.g. `glb,fbx` [default: glb].
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub format: Vec<String>,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(flatten)]
    pub count: PartCountArgs,
    #[command(flatten)]
    pub uv: UvArgs,
    #[command(flatten)]
    pub export: ExportArgs,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// A triangle count per part, where a command meshes.
#[derive(Debug, Args)]
pub struct PartCountArgs {
    /// Mesh each part to about N triangles: its own relative chord is searched by counting,
    /// as --target-triangles does for the scene, and kept with the part (instead of
    /// --chord-tolerance/--relative; the angle and min edge flags still apply).
    #[arg(long, value_name = "N")]
    pub part_triangles: Option<u64>,
}

impl PartCountArgs {
    /// The count asked for, checked against the flags it replaces.
    pub fn get(&self, mesh: &MeshArgs) -> Result<Option<u64>, BadArgument> {
        let Some(n) = self.part_triangles else {
            return Ok(None);
        };
        cadmesh_engine::budget::validate(n)
            .map_err(|e| BadArgument(format!("--part-triangles: {e}")))?;
        if mesh.chord_tolerance.is_some() || mesh.relative.is_some() {
            return Err(BadArgument(
                "--part-triangles chooses each part's chord: leave out --chord-tolerance and --relative"
                    .to_owned(),
            ));
        }
        Ok(Some(n))
    }
}

/// `cadmesh fetch`.
#[derive(Debug, Args)]
pub struct FetchArgs {
    /// The job id (from `submit` or `jobs`).
    pub id: String,
    /// Directory to write the outputs into [default: the current one].
    #[arg(short, long, value_name = "DIR", default_value = ".")]
    pub output: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `cadmesh jobs`.
#[derive(Debug, Args)]
pub struct JobsArgs {
    /// Only jobs in this state (queued, running, done, failed, cancelled); repeatable.
    #[arg(long = "state", value_name = "STATE")]
    pub states: Vec<String>,
    /// Keep printing each job as it changes (Ctrl-C stops).
    #[arg(long)]
    pub watch: bool,
    /// Print JSON (one object per line with --watch).
    #[arg(long)]
    pub json: bool,
}

/// `cadmesh job` and `cadmesh cancel`.
#[derive(Debug, Args)]
pub struct JobArgs {
    /// The job id (from `submit` or `jobs`).
    pub id: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `cadmesh watch`.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// The scene id.
    pub scene: String,
    /// Print one JSON object per change.
    #[arg(long)]
    pub json: bool,
}

/// `cadmesh retessellate`.
#[derive(Debug, Args)]
pub struct RetessellateArgs {
    /// The scene id.
    pub scene: String,
    #[command(flatten)]
    pub select: SelectArgs,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(flatten)]
    pub count: PartCountArgs,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Which parts.
#[derive(Debug, Args)]
#[group(required = true, multiple = false)]
pub struct SelectArgs {
    /// These parts (repeat the flag for several).
    #[arg(long = "part", value_name = "ID")]
    pub parts: Vec<String>,
    /// Every part of the same type as this one.
    #[arg(long, value_name = "ID")]
    pub same_type_as: Option<String>,
    /// Every part with this part's colour.
    #[arg(long, value_name = "ID")]
    pub same_material_as: Option<String>,
    /// The whole scene.
    #[arg(long)]
    pub all: bool,
}

impl SelectArgs {
    /// The engine's selector.
    pub fn selector(&self) -> cadmesh_engine::select::Selector {
        use cadmesh_engine::select::Selector;
        if let Some(id) = &self.same_type_as {
            Selector::SameTypeAs(id.clone())
        } else if let Some(id) = &self.same_material_as {
            Selector::SameMaterialAs(id.clone())
        } else if self.all {
            Selector::All
        } else {
            Selector::Parts(self.parts.clone())
        }
    }
}

impl MeshArgs {
    /// Whether any tessellation flag was given.
    pub fn any(&self) -> bool {
        self.chord_tolerance.is_some()
            || self.relative.is_some()
            || self.angular_tolerance.is_some()
            || self.min_edge_length.is_some()
            || self.max_edge_length.is_some()
            || self.planar.is_some()
    }
}

/// `cadmesh worker`.
#[derive(Debug, Args)]
pub struct WorkerArgs {}

/// `cadmesh convert`.
#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// The STEP file(s). Several go into the directory --output names, in parallel.
    #[arg(required = true, value_name = "IN")]
    pub inputs: Vec<PathBuf>,
    /// The output: a .fbx (FBX 7.4 binary) or .glb (glTF 2.0 binary) file for one input; a
    /// directory (created if missing) for several inputs, or when it ends with `/`, or with
    /// --format.
    #[arg(short, long, value_name = "OUT")]
    pub output: PathBuf,
    /// Formats to write into the --output directory, e.g. `glb,fbx` [default: glb].
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub format: Vec<String>,
    /// Inputs converted at once into a directory [default: one per core].
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(flatten)]
    pub count: PartCountArgs,
    #[command(flatten)]
    pub import: ImportArgs,
    #[command(flatten)]
    pub uv: UvArgs,
    #[command(flatten)]
    pub export: ExportArgs,
    /// Fail when any part cannot be tessellated (default: skip it with a warning).
    #[arg(long)]
    pub strict: bool,
    /// Print a JSON report (counts, per-phase time and peak memory) on stdout.
    #[arg(long)]
    pub json: bool,
}

impl ConvertArgs {
    /// Whether this converts into a directory (several inputs, `--format`, or an output that
    /// is or looks like a directory) rather than to one file.
    pub fn writes_directory(&self) -> bool {
        self.inputs.len() > 1
            || !self.format.is_empty()
            || self.output.is_dir()
            || self.output.as_os_str().to_string_lossy().ends_with('/')
    }
}

/// `cadmesh inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The STEP file.
    pub input: PathBuf,
    /// Print JSON instead of a tree.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(flatten)]
    pub import: ImportArgs,
}

/// `cadmesh check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The STEP file.
    pub input: PathBuf,
    /// Only this part (an id from `inspect --json`); repeatable.
    #[arg(long = "part", value_name = "ID")]
    pub parts: Vec<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(flatten)]
    pub import: ImportArgs,
}

/// Tessellation options.
#[derive(Debug, Args, Clone)]
pub struct MeshArgs {
    /// Chord tolerance in model units (the file's unit after import, usually mm).
    #[arg(
        long,
        value_name = "X",
        conflicts_with = "relative",
        allow_negative_numbers = true
    )]
    pub chord_tolerance: Option<f64>,
    /// Chord tolerance as a fraction of each part's bounding-box diagonal [default: 0.002].
    #[arg(long, value_name = "R", allow_negative_numbers = true)]
    pub relative: Option<f64>,
    /// Angular tolerance in degrees; also the crease angle for split normals [default: 20].
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub angular_tolerance: Option<f64>,
    /// Smallest triangle edge in model units [default: chosen by the mesher].
    #[arg(long, value_name = "L", allow_negative_numbers = true)]
    pub min_edge_length: Option<f64>,
    /// Largest triangle edge in model units, for lightmaps and vertex-animated parts: every
    /// face is then triangulated by cadmesh, shared edges split alike [default: none].
    #[arg(long, value_name = "L", allow_negative_numbers = true)]
    pub max_edge_length: Option<f64>,
    /// Planar faces: `mesher` as BRepMesh makes them, `minimal` from their boundary nodes
    /// alone (the fewest triangles a crack-free mesh allows) [default: mesher].
    #[arg(long, value_name = "HOW", value_parser = ["mesher", "minimal"])]
    pub planar: Option<String>,
    /// Most triangles one part may be expected to get before meshing it is refused.
    #[arg(long, value_name = "N", default_value_t = Limits::default().triangle_budget)]
    pub max_triangles: u64,
    /// Longest the mesher may take for one part, in seconds.
    #[arg(long, value_name = "SECS", allow_negative_numbers = true, default_value_t = Limits::default().part_time_budget.as_secs_f64())]
    pub part_time_budget: f64,
}

/// UV options (they stay with each part, like its tessellation parameters).
#[derive(Debug, Args, Clone, Default)]
pub struct UvArgs {
    /// Write no texture coordinates.
    #[arg(long)]
    pub no_uv: bool,
    /// Atlas width and height, texels [default: 1024].
    #[arg(long, value_name = "TEXELS")]
    pub uv_resolution: Option<u32>,
    /// Empty texels around each chart [default: 4].
    #[arg(long, value_name = "TEXELS")]
    pub uv_padding: Option<u32>,
    /// Largest area-weighted L2 stretch of a merged chart, ≥ 1 [default: 1.1].
    #[arg(long, value_name = "X", allow_negative_numbers = true)]
    pub max_stretch: Option<f64>,
    /// Texels per model unit; the atlas grows to the smallest power of two that holds the part
    /// [default: the part fills --uv-resolution].
    #[arg(long, value_name = "D", allow_negative_numbers = true)]
    pub texel_density: Option<f64>,
    /// Also write a lightmap UV set (glTF TEXCOORD_1, FBX's second UV layer), packed for an
    /// atlas of this many texels [default when given: 512].
    #[arg(long, value_name = "TEXELS", num_args = 0..=1, default_missing_value = "512")]
    pub lightmap: Option<u32>,
}

impl UvArgs {
    /// The change the flags ask of each part's UV settings: on unless --no-uv, the other
    /// options where given.
    pub fn change(&self) -> UvChange {
        UvChange {
            enabled: Some(!self.no_uv),
            max_stretch: self.max_stretch,
            resolution: self.uv_resolution,
            padding: self.uv_padding,
            texels_per_unit: self.texel_density,
            lightmap: self.lightmap,
        }
    }
}

/// `cadmesh uv`.
#[derive(Debug, Args)]
pub struct UvCmdArgs {
    /// The STEP file.
    pub input: PathBuf,
    /// These parts only (repeat the flag) [default: every part].
    #[arg(long = "part", value_name = "ID")]
    pub parts: Vec<String>,
    /// Merge these charts of the one --part into one chart, e.g. --merge 3,4,9 (repeatable).
    #[arg(long, value_name = "CHARTS", value_delimiter = ',', num_args = 1)]
    pub merge: Vec<u32>,
    /// Split this chart of the one --part back into one chart per B-rep face (repeatable).
    #[arg(long, value_name = "CHART")]
    pub split: Vec<u32>,
    /// Forget the part's merges and splits.
    #[arg(long)]
    pub reset: bool,
    /// Draw the atlas (chart outlines on a checker) to this PNG; with several parts, one file
    /// per part, named FILE-stem.PART.png.
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,
    /// Size of the picture, pixels [default: the atlas resolution, at most 2048].
    #[arg(long, value_name = "PIXELS")]
    pub png_size: Option<u32>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub uv: UvArgs,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(flatten)]
    pub import: ImportArgs,
}

/// Import options.
#[derive(Debug, Args, Clone)]
pub struct ImportArgs {
    /// Code page of names that are not UTF-8 (e.g. cp1251, cp1252) [default: detected].
    #[arg(long, value_name = "CP")]
    pub codepage: Option<String>,
    /// A multi-file STEP assembly whose referenced part files are not all beside it imports
    /// the rest (the missing parts as empty nodes, with a warning) instead of failing.
    #[arg(long)]
    pub allow_missing_refs: bool,
}

/// What an export makes beyond LOD0: levels of detail, hidden-geometry removal, structure.
#[derive(Debug, Args, Clone, Default)]
pub struct ExportArgs {
    /// Levels of detail to write, LOD0 included (2 to 8): each further level is meshed again
    /// from the B-rep at twice the chord of the one before, with LOD0's UVs [default: 1].
    #[arg(long, value_name = "N")]
    pub lods: Option<u32>,
    /// Chord factor of each level after LOD0 instead of doubling, increasing, e.g. `3,9`.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "LIST",
        allow_negative_numbers = true
    )]
    pub lod_factors: Vec<f64>,
    /// Triangles each level after LOD0 should draw (each occurrence counted), decreasing,
    /// e.g. `80000,30000`, instead of chord factors: each level's one relative chord is
    /// searched for as --target-triangles does for LOD0; a count the coarsest chord cannot
    /// reach is met by simplifying the level (edge collapse, faces and UVs kept).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub lod_triangles: Vec<u64>,
    /// Leave out what no view from outside the assembly reaches: `parts` (occurrences),
    /// `faces` (those, and B-rep faces hidden in every occurrence of their part) or `off`.
    #[arg(long, value_name = "WHAT", default_value = "off", value_parser = ["off", "parts", "faces"])]
    pub remove_hidden: String,
    /// With --remove-hidden: `remove` what is hidden, or `tag` it (kept, named in the report
    /// and marked `cadmesh_hidden` in the file) for review.
    #[arg(long, value_name = "ACTION", default_value = "remove", value_parser = ["remove", "tag"])]
    pub hidden: String,
    /// With --remove-hidden: view directions spread over the sphere (1 to 16384), besides
    /// the 26 axis, edge and corner directions always looked from [default: 128].
    #[arg(long, value_name = "N")]
    pub hidden_directions: Option<u32>,
    /// With --remove-hidden: rays across the assembly per direction (2 to 4096); a gap of
    /// 2/N of the assembly's diagonal is always crossed [default: 256].
    #[arg(long, value_name = "N")]
    pub hidden_rays: Option<u32>,
    /// Merge parts: `by-material` (one mesh per material per group: the fewest draw calls),
    /// `all` (one mesh per group, a slot per material) or `off`. Merged UV charts are packed
    /// again into one atlas at one texel density.
    #[arg(long, value_name = "HOW", default_value = "off", value_parser = ["off", "by-material", "all"])]
    pub merge: String,
    /// With --merge: the tree depth whose nodes are the groups (0: the whole scene; 1: each
    /// top-level sub-assembly) [default: 0].
    #[arg(long, value_name = "N")]
    pub merge_depth: Option<u32>,
    /// No hierarchy: every occurrence directly under one root, at its world placement.
    #[arg(long)]
    pub flatten: bool,
    /// A part whose faces have different colours becomes one mesh per colour.
    #[arg(long)]
    pub split_by_face_colour: bool,
    /// Triangles the scene should draw (each occurrence counted): every part's chord becomes
    /// the one relative error that lands within 5 % of N (overrides the tolerance flags'
    /// chord; angles stay).
    #[arg(long, value_name = "N")]
    pub target_triangles: Option<u64>,
    /// Export as a saved profile says (`cadmesh profile save`) instead of the flags above:
    /// `NAME`, a profile of the converted file's scene, or `SCENE/NAME`, another scene's.
    #[arg(long, value_name = "[SCENE/]NAME")]
    pub profile: Option<String>,
}

/// A profile named on the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileRef {
    /// The scene it belongs to; `None`: the scene the command works on.
    pub scene: Option<String>,
    /// Its name.
    pub name: String,
}

impl ExportArgs {
    /// The profile `--profile` names; refused beside the export flags it replaces.
    pub fn profile(&self) -> Result<Option<ProfileRef>, BadArgument> {
        let Some(given) = &self.profile else {
            return Ok(None);
        };
        if self.options()? != ExportOptions::default() {
            return Err(BadArgument(
                "--profile gives the export options itself: leave out --lods, --lod-factors, \
                 --lod-triangles, --remove-hidden, --merge, --flatten, --split-by-face-colour \
                 and --target-triangles"
                    .to_owned(),
            ));
        }
        let (scene, name) = match given.split_once('/') {
            Some((scene, name)) => (Some(scene.to_owned()), name.to_owned()),
            None => (None, given.clone()),
        };
        if name.is_empty() || scene.as_deref() == Some("") {
            return Err(BadArgument(format!(
                "--profile {given}: give NAME or SCENE/NAME"
            )));
        }
        Ok(Some(ProfileRef { scene, name }))
    }

    /// The export options asked for.
    pub fn options(&self) -> Result<ExportOptions, BadArgument> {
        Ok(ExportOptions {
            lods: self.chain()?,
            hidden: self.hidden()?,
            structure: self.structure()?,
            target_triangles: match self.target_triangles {
                Some(t) => {
                    cadmesh_engine::budget::validate(t)
                        .map_err(|e| BadArgument(format!("--target-triangles: {e}")))?;
                    Some(t)
                }
                None => None,
            },
        })
    }

    fn structure(&self) -> Result<StructureOptions, BadArgument> {
        let merge = match self.merge.as_str() {
            "by-material" => Merge::ByMaterial,
            "all" => Merge::All,
            _ => Merge::Off,
        };
        if merge == Merge::Off && self.merge_depth.is_some() {
            return Err(BadArgument(
                "--merge-depth goes with --merge by-material|all".to_owned(),
            ));
        }
        let options = StructureOptions {
            merge,
            merge_depth: self.merge_depth.unwrap_or(0),
            flatten: self.flatten,
            split_by_face_colour: self.split_by_face_colour,
        };
        options
            .validate()
            .map_err(|e| BadArgument(format!("--merge-depth: {e}")))?;
        Ok(options)
    }

    fn hidden(&self) -> Result<HiddenOptions, BadArgument> {
        let mode = match self.remove_hidden.as_str() {
            "parts" => HiddenMode::Parts,
            "faces" => HiddenMode::Faces,
            _ => HiddenMode::Off,
        };
        let defaults = HiddenOptions::default();
        let options = HiddenOptions {
            mode,
            tag_only: self.hidden == "tag",
            directions: self.hidden_directions.unwrap_or(defaults.directions),
            rays_across: self.hidden_rays.unwrap_or(defaults.rays_across),
        };
        if mode == HiddenMode::Off
            && (options.tag_only || self.hidden_directions.is_some() || self.hidden_rays.is_some())
        {
            return Err(BadArgument(
                "--hidden, --hidden-directions and --hidden-rays go with --remove-hidden parts|faces"
                    .to_owned(),
            ));
        }
        options.validate().map_err(|e| {
            BadArgument(
                e.replace("hidden directions", "--hidden-directions")
                    .replace("hidden rays across", "--hidden-rays"),
            )
        })?;
        Ok(options)
    }

    /// The chain asked for; `None` for one level.
    fn chain(&self) -> Result<Option<LodChain>, BadArgument> {
        let factors = &self.lod_factors;
        let bad = |e: cadmesh_engine::tessellation::ParamsError| {
            BadArgument(format!("--{}", flag_for(&e.to_string())))
        };
        let triangles = &self.lod_triangles;
        if !triangles.is_empty() {
            if !factors.is_empty() {
                return Err(BadArgument(
                    "--lod-triangles and --lod-factors both give the levels; choose one".to_owned(),
                ));
            }
            if let Some(n) = self.lods.filter(|&n| n as usize != triangles.len() + 1) {
                return Err(BadArgument(format!(
                    "--lods {n} disagrees with --lod-triangles, which gives {} levels",
                    triangles.len() + 1
                )));
            }
            return LodChain::from_triangles(triangles.clone())
                .map(Some)
                .map_err(bad);
        }
        if !factors.is_empty() {
            if let Some(n) = self.lods.filter(|&n| n as usize != factors.len() + 1) {
                return Err(BadArgument(format!(
                    "--lods {n} disagrees with --lod-factors, which gives {} levels",
                    factors.len() + 1
                )));
            }
            return LodChain::from_factors(factors.clone())
                .map(Some)
                .map_err(bad);
        }
        match self.lods {
            Some(0) => Err(BadArgument("--lods must be at least 1".to_owned())),
            Some(n) if n > 1 => LodChain::doubling(n).map(Some).map_err(bad),
            _ => Ok(None),
        }
    }
}

/// A checked argument problem, reported with exit code 2.
#[derive(Debug)]
pub struct BadArgument(pub String);

impl MeshArgs {
    /// The tessellation parameters asked for.
    pub fn params(&self) -> Result<TessellationParams, BadArgument> {
        let defaults = TessellationParams::default();
        let chord = match (self.chord_tolerance, self.relative) {
            (Some(a), _) => Chord::Absolute(a),
            (None, Some(r)) => Chord::Relative(r),
            (None, None) => defaults.chord,
        };
        let params = TessellationParams {
            chord,
            angle_deg: self.angular_tolerance.unwrap_or(defaults.angle_deg),
            min_edge: self.min_edge_length.unwrap_or(defaults.min_edge),
            max_edge: self.max_edge_length.unwrap_or(defaults.max_edge),
            planar: match self.planar.as_deref() {
                Some("minimal") => PlanarFaces::Minimal,
                Some(_) => PlanarFaces::Mesher,
                None => defaults.planar,
            },
        };
        params
            .validate()
            .map_err(|e| BadArgument(format!("--{}", flag_for(&e.to_string()))))?;
        Ok(params)
    }

    /// The per-request limits.
    pub fn limits(&self) -> Result<Limits, BadArgument> {
        if !(self.part_time_budget > 0.0 && self.part_time_budget.is_finite()) {
            return Err(BadArgument(format!(
                "--part-time-budget must be a positive number of seconds, got {}",
                self.part_time_budget
            )));
        }
        Ok(Limits {
            triangle_budget: self.max_triangles,
            part_time_budget: Duration::from_secs_f64(self.part_time_budget),
            ..Limits::default()
        })
    }
}

/// Rewrites an engine field name at the start of a message into its flag spelling.
fn flag_for(message: &str) -> String {
    let (field, rest) = message.split_once(' ').unwrap_or((message, ""));
    format!("{} {rest}", field.replace('_', "-"))
}

impl ImportArgs {
    /// The import options asked for.
    pub fn options(&self) -> Result<ImportOptions, BadArgument> {
        let codepage = match &self.codepage {
            None => None,
            Some(label) => Some(Codepage::from_label(label).ok_or_else(|| {
                BadArgument(format!(
                    "--codepage: unknown code page '{label}' (try cp1251, cp1252, cp1250, utf-8, shift_jis)"
                ))
            })?),
        };
        Ok(ImportOptions {
            codepage,
            allow_missing_references: self.allow_missing_refs,
        })
    }
}
