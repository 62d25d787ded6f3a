//! Progress reporting and cooperative stopping for long work (STEP translation, meshing).
//!
//! A [`Progress`] is cheap to clone and thread-safe: OCCT reports from its own worker threads.
//! Work stops when [`Progress::should_stop`] turns true, which happens when the caller cancels
//! (a client went away, Ctrl-C) or the time budget runs out.

use crate::schedule::Ticket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One progress report.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressEvent {
    /// What is being done, e.g. "parse", "transfer", "mesh".
    pub phase: String,
    /// Fraction done within the phase, 0..=1; OCCT's phases that cannot tell report 0.
    pub fraction: f64,
    /// A part that has just become available while its file is still being imported.
    pub available: Option<PartAvailable>,
}

/// A part of a file being imported part by part that can be seen and meshed already: the
/// scene's importing record holds it ([`crate::store::Store::importing_scene`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PartAvailable {
    /// The scene being imported.
    pub scene_id: String,
    /// The part (its id in the scene, as it will be in the whole scene).
    pub part_id: String,
    /// Parts read so far, and in the file.
    pub read: usize,
    /// See `read`.
    pub total: usize,
}

type Reporter = dyn Fn(&ProgressEvent) + Send + Sync;
type Condition = dyn Fn() -> bool + Send + Sync;

/// Handle through which long work reports progress and learns that it must stop.
#[derive(Clone)]
pub struct Progress {
    inner: Arc<Inner>,
}

struct Inner {
    parent: Option<Progress>,
    cancelled: AtomicBool,
    deadline: Mutex<Option<Instant>>,
    reporter: Option<Box<Reporter>>,
    /// Polled on every stop check: true means cancelled (e.g. the client's stream closed).
    cancel_when: Option<Box<Condition>>,
    /// Who the work is for and how urgent it is, for the scheduler; inherited by children.
    ticket: Option<Ticket>,
    // OCCT calls back thousands of times a second; only changes of ≥ 1 % or of phase go out.
    last: Mutex<(String, f64)>,
}

/// Why work stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// [`Progress::cancel`] was called.
    Cancelled,
    /// The time budget ran out.
    TimedOut,
}

impl Progress {
    /// A progress that nobody listens to and that never stops.
    pub fn silent() -> Progress {
        Progress::build(None)
    }

    /// A progress that calls `reporter` on each noticeable change.
    pub fn new(reporter: impl Fn(&ProgressEvent) + Send + Sync + 'static) -> Progress {
        Progress::build(Some(Box::new(reporter)))
    }

    fn build(reporter: Option<Box<Reporter>>) -> Progress {
        Progress {
            inner: Arc::new(Inner {
                parent: None,
                cancelled: AtomicBool::new(false),
                deadline: Mutex::new(None),
                reporter,
                cancel_when: None,
                ticket: None,
                last: Mutex::new((String::new(), -1.0)),
            }),
        }
    }

    /// A progress for one piece of a larger job: it stops when this one does or when its own
    /// budget runs out, and reports through this one.
    pub fn child(&self, budget: Option<Duration>) -> Progress {
        Progress {
            inner: Arc::new(Inner {
                parent: Some(self.clone()),
                cancelled: AtomicBool::new(false),
                deadline: Mutex::new(budget.map(|b| Instant::now() + b)),
                reporter: None,
                cancel_when: None,
                ticket: None,
                last: Mutex::new((String::new(), -1.0)),
            }),
        }
    }

    /// A progress that reports to `reporter` and stops when this one does.
    pub fn reporting(&self, reporter: impl Fn(&ProgressEvent) + Send + Sync + 'static) -> Progress {
        Progress {
            inner: Arc::new(Inner {
                parent: Some(self.clone()),
                cancelled: AtomicBool::new(false),
                deadline: Mutex::new(None),
                reporter: Some(Box::new(reporter)),
                cancel_when: None,
                ticket: None,
                last: Mutex::new((String::new(), -1.0)),
            }),
        }
    }

    /// A progress that also stops, as cancelled, as soon as `gone` returns true. `gone` is
    /// polled on every stop check, so a client that leaves is noticed even by work that
    /// reports nothing (a long face in BRepMesh, a worker request).
    pub fn cancelled_when(&self, gone: impl Fn() -> bool + Send + Sync + 'static) -> Progress {
        Progress {
            inner: Arc::new(Inner {
                parent: Some(self.clone()),
                cancelled: AtomicBool::new(false),
                deadline: Mutex::new(None),
                reporter: None,
                cancel_when: Some(Box::new(gone)),
                ticket: None,
                last: Mutex::new((String::new(), -1.0)),
            }),
        }
    }

    /// A progress for work done under `ticket` (see [`crate::schedule`]); stops when this one
    /// does and reports through it.
    pub fn with_ticket(&self, ticket: Ticket) -> Progress {
        Progress {
            inner: Arc::new(Inner {
                parent: Some(self.clone()),
                cancelled: AtomicBool::new(false),
                deadline: Mutex::new(None),
                reporter: None,
                cancel_when: None,
                ticket: Some(ticket),
                last: Mutex::new((String::new(), -1.0)),
            }),
        }
    }

    /// The ticket of the nearest progress (this one or an ancestor) that has one.
    pub fn ticket(&self) -> Option<&Ticket> {
        match &self.inner.ticket {
            Some(t) => Some(t),
            None => self.inner.parent.as_ref().and_then(Progress::ticket),
        }
    }

    /// Sets (or clears) the time budget from now on.
    pub fn set_budget(&self, budget: Option<Duration>) {
        let deadline = budget.map(|b| Instant::now() + b);
        *lock(&self.inner.deadline) = deadline;
    }

    /// Asks the work to stop at its next check.
    pub fn cancel(&self) {
        self.inner.cancelled.store(true, Ordering::Relaxed);
    }

    /// Whether the work should stop now, and why.
    pub fn stop_reason(&self) -> Option<StopReason> {
        if self.inner.cancelled.load(Ordering::Relaxed) {
            return Some(StopReason::Cancelled);
        }
        if self.inner.cancel_when.as_ref().is_some_and(|gone| gone()) {
            self.cancel();
            return Some(StopReason::Cancelled);
        }
        if let Some(reason) = self.inner.parent.as_ref().and_then(Progress::stop_reason) {
            return Some(reason);
        }
        match *lock(&self.inner.deadline) {
            Some(deadline) if Instant::now() >= deadline => Some(StopReason::TimedOut),
            _ => None,
        }
    }

    /// Time left before the nearest budget (this one's or an ancestor's) runs out.
    pub fn remaining(&self) -> Option<Duration> {
        let own = lock(&self.inner.deadline).map(|d| d.saturating_duration_since(Instant::now()));
        let parent = self.inner.parent.as_ref().and_then(Progress::remaining);
        match (own, parent) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Whether the work should stop now.
    pub fn should_stop(&self) -> bool {
        self.stop_reason().is_some()
    }

    /// Reports progress; rate-limited to changes of a percent or of phase. A progress without
    /// a reporter of its own forwards to its parent's.
    pub fn report(&self, phase: &str, fraction: f64) {
        let Some(reporter) = &self.inner.reporter else {
            if let Some(parent) = &self.inner.parent {
                parent.report(phase, fraction);
            }
            return;
        };
        let fraction = fraction.clamp(0.0, 1.0);
        {
            let mut last = lock(&self.inner.last);
            if last.0 == phase && (fraction - last.1).abs() < 0.01 {
                return;
            }
            *last = (phase.to_owned(), fraction);
        }
        reporter(&ProgressEvent {
            phase: phase.to_owned(),
            fraction,
            available: None,
        });
    }

    /// Reports that a part has become available, not rate-limited (one is sent per stored
    /// importing record: at most a few a second).
    pub fn report_available(&self, phase: &str, available: PartAvailable) {
        let Some(reporter) = &self.inner.reporter else {
            if let Some(parent) = &self.inner.parent {
                parent.report_available(phase, available);
            }
            return;
        };
        reporter(&ProgressEvent {
            phase: phase.to_owned(),
            fraction: available.read as f64 / available.total.max(1) as f64,
            available: Some(available),
        });
    }
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Progress")
            .field("stop_reason", &self.stop_reason())
            .finish()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic in a reporter must not poison progress for everyone else.
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_and_cancel_stop_work() {
        let p = Progress::silent();
        assert_eq!(p.stop_reason(), None);
        p.set_budget(Some(Duration::ZERO));
        assert_eq!(p.stop_reason(), Some(StopReason::TimedOut));
        p.set_budget(None);
        assert_eq!(p.stop_reason(), None);
        let child = p.child(Some(Duration::from_secs(3600)));
        assert_eq!(child.stop_reason(), None);
        p.clone().cancel();
        assert_eq!(p.stop_reason(), Some(StopReason::Cancelled));
        assert_eq!(child.stop_reason(), Some(StopReason::Cancelled));
        assert_eq!(
            p.child(Some(Duration::ZERO)).stop_reason(),
            Some(StopReason::Cancelled)
        );
        let fresh = Progress::silent();
        assert_eq!(
            fresh.child(Some(Duration::ZERO)).stop_reason(),
            Some(StopReason::TimedOut)
        );
    }

    #[test]
    fn a_condition_cancels_without_any_report() {
        let gone = Arc::new(AtomicBool::new(false));
        let flag = gone.clone();
        let p = Progress::silent().cancelled_when(move || flag.load(Ordering::Relaxed));
        let child = p.child(None);
        assert_eq!(child.stop_reason(), None);
        gone.store(true, Ordering::Relaxed);
        assert_eq!(child.stop_reason(), Some(StopReason::Cancelled));
        gone.store(false, Ordering::Relaxed);
        assert_eq!(
            p.stop_reason(),
            Some(StopReason::Cancelled),
            "cancel is sticky"
        );
    }

    #[test]
    fn reports_are_rate_limited() {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let sink = seen.clone();
        let p = Progress::new(move |e| sink.lock().unwrap().push(e.clone()));
        for i in 0..1000 {
            p.report("mesh", i as f64 / 1000.0);
        }
        p.report("export", 0.0);
        let seen = seen.lock().unwrap();
        assert!(seen.len() <= 102, "{} reports", seen.len());
        assert_eq!(seen.last().unwrap().phase, "export");
    }
}
