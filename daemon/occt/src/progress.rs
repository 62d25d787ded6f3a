//! The Rust object that C++ calls back into while OCCT works.

use cadmesh_engine::progress::Progress;

/// Handed to C++ by reference for the duration of one call; thread-safe because OCCT reports
/// and polls from its own worker threads.
pub struct ProgressSink {
    progress: Progress,
}

impl ProgressSink {
    pub(crate) fn new(progress: &Progress) -> ProgressSink {
        ProgressSink {
            progress: progress.clone(),
        }
    }

    pub(crate) fn report(&self, position: f64, phase: &str) {
        self.progress.report(phase, position);
    }

    pub(crate) fn should_stop(&self) -> bool {
        self.progress.should_stop()
    }
}
