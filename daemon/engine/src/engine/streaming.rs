//! Parts available while their file is still being read: as the parts of a file read part by
//! part come in, their B-reps are stored and the scene of the parts so far is written as the
//! scene's importing record ([`crate::store::Store::put_importing`]), and the import's
//! progress tells who watches which part is there, so that a client shows and meshes parts
//! long before the last one is read.
//!
//! Building that scene costs time that grows with the parts read, so it is written at most
//! every [`MIN_INTERVAL`], and never more often than [`COST_SHARE`] of the time allows: a
//! plant of 1,400 parts gets a few dozen records, not 1,400. B-reps wait in memory for the next
//! record (they are written with it, so that none is stored without a record that keeps it).

use crate::import::{build_scene_with, part_id, ImportOptions};
use crate::progress::{PartAvailable, Progress};
use crate::scene::{BrepKey, SceneId};
use crate::split::PartDone;
use crate::store::{ImportState, Store};
use crate::tessellation::TessellationParams;
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use tracing::warn;

/// At most one importing record per this long.
const MIN_INTERVAL: Duration = Duration::from_millis(500);
/// Writing records takes at most this share of the import's time (a record that took 0.1 s
/// waits 0.9 s before the next).
const COST_SHARE: f64 = 0.1;

/// The parts of one import so far, and when they were last written.
pub(super) struct Streaming<'a> {
    store: &'a Store,
    id: &'a SceneId,
    source_name: &'a str,
    options: &'a ImportOptions,
    progress: &'a Progress,
    /// When the import started.
    started: Instant,
    state: Mutex<State>,
}

#[derive(Default)]
struct State {
    /// The B-rep key of each prototype read, by entry.
    keys: HashMap<String, BrepKey>,
    /// B-reps read since the last record.
    pending: Vec<(BrepKey, Vec<u8>)>,
    /// When the last record was written, and what it cost.
    last: Option<(Instant, Duration)>,
    /// When the first record was written, from the import's start: the time a client waits
    /// for its first part.
    first: Option<Duration>,
    /// Time the readers' threads spent here (hashing, building and writing records): what
    /// streaming costs the import.
    spent: Duration,
}

impl<'a> Streaming<'a> {
    pub(super) fn new(
        store: &'a Store,
        id: &'a SceneId,
        source_name: &'a str,
        options: &'a ImportOptions,
        progress: &'a Progress,
        started: Instant,
    ) -> Streaming<'a> {
        Streaming {
            store,
            id,
            source_name,
            options,
            progress,
            started,
            state: Mutex::default(),
        }
    }

    /// Takes in one part whose read ended; writes the record of the parts so far when it is
    /// due. The last part writes none: the whole scene follows at once.
    pub(super) fn part_read(&self, done: PartDone<'_>) {
        let entered = Instant::now();
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        self.record(&mut state, done);
        state.spent += entered.elapsed();
    }

    fn record(&self, state: &mut State, done: PartDone<'_>) {
        let mut last_entry = None;
        for (entry, brep) in &done.breps {
            let key = BrepKey(*blake3::hash(brep).as_bytes());
            state.keys.insert(entry.clone(), key);
            state.pending.push((key, brep.to_vec()));
            last_entry = Some(entry.clone());
        }
        let due = match state.last {
            None => true,
            Some((at, cost)) => {
                at.elapsed() >= MIN_INTERVAL.max(cost.mul_f64(1.0 / COST_SHARE - 1.0))
            }
        };
        let Some(entry) = last_entry.filter(|_| due && done.read < done.total) else {
            return;
        };
        let started = Instant::now();
        let Some(doc) = (done.so_far)() else {
            return;
        };
        let Ok((mut scene, _)) = build_scene_with(
            self.id.clone(),
            self.source_name,
            doc,
            self.options,
            TessellationParams::default(),
            &state.keys,
        ) else {
            // Nothing with faces yet.
            return;
        };
        let read = ImportState {
            parts_read: done.read,
            parts_total: done.total,
        };
        scene.reader = format!(
            "importing: {} of {} parts read",
            read.parts_read, read.parts_total
        );
        if let Err(e) = self.store.put_importing(&scene, read, &state.pending) {
            // The import goes on; only its parts are not seen before it ends.
            warn!(error = %e, "cannot store the parts read so far");
            return;
        }
        state.pending.clear();
        state.first.get_or_insert_with(|| self.started.elapsed());
        state.last = Some((Instant::now(), started.elapsed()));
        self.progress.report_available(
            "parts read",
            PartAvailable {
                scene_id: self.id.0.clone(),
                part_id: part_id(self.id, &entry).0,
                read: done.read,
                total: done.total,
            },
        );
    }

    /// When the import started.
    pub(super) fn started(&self) -> Instant {
        self.started
    }

    /// Time the readers spent storing parts as they came.
    pub(super) fn spent(&self) -> Duration {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).spent
    }

    /// When the first part was available, from the import's start; None when no importing
    /// record was written (then none is in the store).
    pub(super) fn first_available(&self) -> Option<Duration> {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).first
    }
}
