//! `WatchScene`: changes to a scene, from any client, to every client watching it. Handlers
//! that change a scene publish here once their change is stored; watchers get the events in
//! order. A watcher that falls more than [`BACKLOG`] events behind misses the oldest (it is
//! told which parts changed, so the next event it gets is still correct to act on).

use cadmesh_proto::v1 as pb;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use tokio::sync::broadcast;

/// Events kept for a slow watcher.
pub const BACKLOG: usize = 256;

/// The scenes being watched, each with its channel.
#[derive(Clone, Default)]
pub struct Watchers {
    scenes: Arc<Mutex<HashMap<String, broadcast::Sender<pb::SceneEvent>>>>,
}

impl Watchers {
    /// A receiver of `scene`'s events from now on.
    pub fn subscribe(&self, scene: &str) -> broadcast::Receiver<pb::SceneEvent> {
        let mut scenes = self.scenes.lock().unwrap_or_else(|p| p.into_inner());
        scenes
            .entry(scene.to_owned())
            .or_insert_with(|| broadcast::channel(BACKLOG).0)
            .subscribe()
    }

    /// Tells `scene`'s watchers (if any) about `event`.
    pub fn publish(&self, scene: &str, event: pb::SceneEvent) {
        let mut scenes = self.scenes.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(tx) = scenes.get(scene) {
            if tx.send(event).is_err() {
                // Nobody listens any more.
                scenes.remove(scene);
            }
        }
    }
}
