//! Where a command's work happens: [`Embedded`] runs the engine in this process, [`Remote`]
//! asks a `cadmeshd`. Both implement [`Client`] and answer in the engine's own types (the remote
//! side translates the wire once, through `cadmesh_proto::convert`), so each command is
//! written once and prints through one code path whichever way it ran.
//!
//! Progress and Ctrl-C behave the same on both sides: every call takes the command's
//! [`Progress`]; embedded, the engine checks it; remote, the call is dropped when it says stop
//! (the daemon sees its client go and cancels the work) and the daemon's progress events are
//! reported through it.

mod embedded;
mod remote;

pub use embedded::Embedded;
pub use remote::Remote;

use crate::failure::Failure;
use cadmesh_engine::engine::{ChartEdit, ExportOptions, Imported, MeshCheck};
use cadmesh_engine::export::structure::StructureReport;
use cadmesh_engine::export::Format;
use cadmesh_engine::hidden::HiddenReport;
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::profile::ExportProfile;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::Scene;
use cadmesh_engine::select::Selector;
use cadmesh_engine::stats::Stats;
use cadmesh_engine::store::SceneListing;
use cadmesh_engine::tessellation::TessellationParams;
use cadmesh_engine::uv::{PartCharts, UvChange};
use cadmesh_geometry::mesh::Mesh;
use std::path::Path;

/// What to change on the selected parts before meshing them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PartChange {
    /// New tessellation parameters; `None` keeps each part's.
    pub params: Option<TessellationParams>,
    /// New UV settings; `None` keeps each part's.
    pub uv: Option<UvChange>,
    /// Each part meshed to about this many triangles (its own chord searched; `params` then
    /// gives the rest).
    pub part_triangles: Option<u64>,
}

/// What meshing a selection did.
#[derive(Debug, Clone, Default)]
pub struct Tessellated {
    /// Counts of the selected parts at their new settings.
    pub stats: Stats,
    /// Parts that could not be meshed, each message naming the part.
    pub failures: Vec<String>,
    /// Notes worth showing (faces the mesher gave up on), each naming the part.
    pub warnings: Vec<String>,
    /// Parts meshed now and parts taken from the cache.
    pub meshed: usize,
    /// See `meshed`.
    pub cached: usize,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Where the UV step's time went (embedded only: the daemon logs its own).
    pub uv: cadmesh_geometry::uv::UnwrapProfile,
    /// With `part_triangles`: each part's chord found.
    pub budget: Option<cadmesh_engine::budget::BudgetReport>,
}

/// What a daemon says it is doing.
#[derive(Debug, Clone, Default)]
pub struct ServerStatus {
    /// Its version.
    pub version: String,
    /// Its scheduler: slots, queues, waiting times.
    pub scheduler: cadmesh_engine::schedule::SchedulerStatus,
    /// Its cache's size on disk, bytes, and its scenes.
    pub cache_bytes: u64,
    /// See `cache_bytes`.
    pub scenes: u32,
}

/// A change to a watched scene, made by some client of the daemon.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneChange {
    /// Who made it (its `x-cadmesh-client`, or its connection).
    pub by_client: String,
    /// What changed.
    pub kind: SceneChangeKind,
}

/// See [`SceneChange`].
#[derive(Debug, Clone, PartialEq)]
pub enum SceneChangeKind {
    /// These parts have new meshes (their parameters or UVs changed).
    Parts(Vec<ChangedPart>),
    /// The scene was removed from the cache.
    Deleted,
}

/// A part in a [`SceneChangeKind::Parts`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChangedPart {
    /// The part's id.
    pub id: String,
    /// Its name.
    pub name: String,
    /// Its mesh's new revision.
    pub revision: String,
    /// Triangles of its new mesh.
    pub triangles: u64,
}

/// A farm job as the daemon reports it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Job {
    pub id: String,
    pub input: String,
    pub out_dir: String,
    /// "glb", "fbx".
    pub formats: Vec<String>,
    /// "queued", "running", "done", "failed", "cancelled".
    pub state: String,
    pub node: String,
    pub attempts: u32,
    pub phase: String,
    pub fraction: f64,
    pub outputs: Vec<String>,
    pub parts: u32,
    pub triangles: u64,
    pub seconds: f64,
    pub import_cached: bool,
    pub error: String,
    pub submitted_at: u64,
    pub finished_at: u64,
    /// The outputs are in the farm's store (`outputs` are its names).
    pub out_to_farm: bool,
    /// The export profile its options came from (`SCENE/NAME`), or empty.
    pub profile: String,
}

/// What `submit` asks of the farm.
#[derive(Debug, Clone)]
pub struct JobRequest {
    /// Paths on the nodes' storage.
    pub inputs: Vec<std::path::PathBuf>,
    /// Names of files stored with [`JobQueue::put_file`].
    pub uploaded: Vec<String>,
    /// None: the outputs go to the farm's store.
    pub out_dir: Option<std::path::PathBuf>,
    pub formats: Vec<Format>,
    pub params: Option<TessellationParams>,
    pub uv: UvChange,
    /// Levels of detail, hidden-geometry removal.
    pub export: ExportOptions,
    /// An export profile (scene, name) the daemon reads when the jobs are submitted, in place
    /// of `export`.
    pub profile: Option<(String, String)>,
    /// Each part meshed to about this many triangles.
    pub part_triangles: Option<u64>,
}

/// What an export did beyond writing the file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Exported {
    /// With levels of detail: triangles per level, LOD0 first, each part once.
    pub lod_triangles: Vec<u64>,
    /// With levels of detail: how each level after LOD0 was made.
    pub lod_levels: Vec<cadmesh_engine::engine::LevelMade>,
    /// With hidden-geometry removal: what it found.
    pub hidden: Option<HiddenReport>,
    /// With a structure step: what it changed.
    pub structure: Option<StructureReport>,
    /// With a triangle budget: the error chosen.
    pub budget: Option<cadmesh_engine::budget::BudgetReport>,
}

/// The farm's queue, which only a daemon started with --nats has.
pub trait JobQueue {
    fn submit(&mut self, request: &JobRequest) -> Result<Vec<Job>, Failure>;
    /// Jobs in `states` (all when empty).
    fn jobs(&mut self, states: &[String]) -> Result<Vec<Job>, Failure>;
    fn job(&mut self, id: &str) -> Result<Job, Failure>;
    fn cancel(&mut self, id: &str) -> Result<Job, Failure>;
    /// Stores local file `path` in the farm's store; its name there.
    fn put_file(&mut self, path: &std::path::Path, progress: &Progress) -> Result<String, Failure>;
    /// Copies stored file `name` to `to` (written under a temporary name, then renamed);
    /// its size.
    fn fetch_file(
        &mut self,
        name: &str,
        to: &std::path::Path,
        progress: &Progress,
    ) -> Result<u64, Failure>;
    /// `on_job` for every job now, then for each change, until `progress` says stop.
    fn watch_jobs(
        &mut self,
        states: &[String],
        on_job: &mut dyn FnMut(&Job),
        progress: &Progress,
    ) -> Result<(), Failure>;
}

/// `on_part(done, total)` as parts finish meshing.
pub type OnPart<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// The operations the commands are made of.
pub trait Client {
    /// Imports `path` through the cache.
    fn import(
        &mut self,
        path: &Path,
        options: &ImportOptions,
        progress: &Progress,
    ) -> Result<Imported, Failure>;

    /// Every scene in the cache.
    fn scenes(&mut self) -> Result<Vec<SceneListing>, Failure>;

    /// The scene with id `id`.
    fn scene(&mut self, id: &str) -> Result<Scene, Failure>;

    /// Saves `profile` for scene `scene` (replacing one of the same name).
    fn save_profile(&mut self, scene: &str, profile: &ExportProfile) -> Result<(), Failure>;

    /// Scene `scene`'s export profiles, by name.
    fn profiles(&mut self, scene: &str) -> Result<Vec<ExportProfile>, Failure>;

    /// Removes scene `scene`'s export profile `name`.
    fn delete_profile(&mut self, scene: &str, name: &str) -> Result<(), Failure>;

    /// Applies `change` to the parts `selector` picks in `scene`, and meshes them (from the
    /// cache where it can).
    fn tessellate(
        &mut self,
        scene: &Scene,
        selector: &Selector,
        change: &PartChange,
        progress: &Progress,
        on_part: OnPart,
    ) -> Result<Tessellated, Failure>;

    /// The relative chord at which the scene draws about `target` triangles, counted with
    /// `base` for every part (or each part's own parameters); changes and caches nothing.
    fn fit_budget(
        &mut self,
        scene: &Scene,
        target: u64,
        base: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<cadmesh_engine::budget::BudgetReport, Failure>;

    /// Meshes the parts `selector` picks afresh (at `params`, or each at its own) and
    /// measures them against their exact surfaces; changes and caches nothing.
    fn check(
        &mut self,
        scene: &Scene,
        selector: &Selector,
        params: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<MeshCheck, Failure>;

    /// Counts for the parts `selector` picks, at their current settings, without meshing.
    fn stats(&mut self, scene: &Scene, selector: &Selector) -> Result<Stats, Failure>;

    /// Writes `scene` as `format` to `out`, each part at its own settings, with what
    /// `options` ask for beyond LOD0 (levels of detail, hidden-geometry removal).
    fn export(
        &mut self,
        scene: &Scene,
        format: Format,
        options: &ExportOptions,
        out: &mut std::fs::File,
        progress: &Progress,
    ) -> Result<Exported, Failure>;

    /// Prototype `part`'s mesh at its current settings.
    fn mesh(&mut self, scene: &Scene, part: usize, progress: &Progress) -> Result<Mesh, Failure>;

    /// Another client on the same engine or daemon, for a thread of its own (batch
    /// conversions run several at once).
    fn fork(&self) -> Box<dyn Client + Send>;

    /// The farm's job queue (only a daemon has one: embedded, this is a usage error).
    fn job_queue(&mut self) -> Result<&mut dyn JobQueue, Failure>;

    /// What the daemon is doing (only a daemon has a status: embedded, this is a usage error).
    fn status(&mut self) -> Result<ServerStatus, Failure>;

    /// Follows scene `id`: `on_change` for each change other clients (or this one) make, until
    /// the scene is deleted or `progress` says stop. Only a daemon has other clients:
    /// embedded, this is a usage error. `on_watching` runs once the daemon listens for us.
    fn watch(
        &mut self,
        id: &str,
        on_watching: &mut dyn FnMut(),
        on_change: &mut dyn FnMut(&SceneChange),
        progress: &Progress,
    ) -> Result<(), Failure>;

    /// Prototype `part`'s charts, after applying `options` and then `edit` (a refused merge
    /// changes nothing and fails). Asking for a part's charts turns its UVs on.
    fn charts(
        &mut self,
        scene: &Scene,
        part: usize,
        options: Option<&UvChange>,
        edit: Option<&ChartEdit>,
        progress: &Progress,
    ) -> Result<PartCharts, Failure>;
}

/// The export options a command runs with: its flags', or those of the profile `--profile`
/// names — of `scene` (the scene it works on) unless the flag names another.
pub fn export_options(
    c: &mut dyn Client,
    args: &crate::args::ExportArgs,
    scene: &str,
) -> Result<ExportOptions, Failure> {
    let Some(named) = args.profile()? else {
        return Ok(args.options()?);
    };
    let scene = named.scene.as_deref().unwrap_or(scene);
    let profiles = c.profiles(scene)?;
    match profiles.iter().find(|p| p.name == named.name) {
        Some(p) => Ok(p.options.clone()),
        None => Err(cadmesh_engine::Error::UnknownProfile {
            scene: scene.to_owned(),
            name: named.name,
            known: profiles.into_iter().map(|p| p.name).collect(),
        }
        .into()),
    }
}
