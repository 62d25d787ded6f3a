//! Who runs next: every unit of kernel work (meshing one part, importing one file) takes one of
//! a fixed number of slots (one per OCCT worker), and when several wait, the scheduler picks.
//!
//! - **Classes.** A [`Ticket`] says whether its work is [`Class::Interactive`] (a person waits
//!   on it: one part re-tessellated, its charts) or [`Class::Bulk`] (whole-scene tessellation,
//!   exports, imports, farm jobs). Interactive units go first.
//! - **Bulk is never starved.** While bulk units wait, at most [`INTERACTIVE_BURST`]
//!   interactive units are granted in a row; the next grant goes to bulk. So under a flood of
//!   interactive requests bulk still gets one slot-turn in `INTERACTIVE_BURST + 1`, and
//!   without one it gets every free slot.
//! - **Fairness between clients.** Within a class, clients take turns (round robin over the
//!   clients with waiting units, each client's own units in arrival order), so one client's
//!   flood delays another client by at most one unit per flooding client.
//! - **A slot kept free while people edit.** With two slots or more, bulk work may not take
//!   the last free slot while interactive work arrived within [`EDITING_WINDOW`]: an edit that
//!   comes then starts at once instead of waiting for a unit of someone's export to end. Bulk
//!   keeps the other slots, and the last one again once editing has paused.
//! - **Bulk requests are units.** A whole-scene request queues one unit per part, so
//!   interactive units run between them instead of waiting for the whole request.
//! - **Superseded work is dropped.** A request may name a key (client, scene, parts): a newer
//!   request with the same key makes the older one's units that have not started return
//!   [`Refusal::Superseded`] without running.
//! - **Back-pressure.** Bulk requests beyond [`Scheduler::max_bulk_requests`] are refused at
//!   admission ([`Scheduler::admit`]) instead of piling up.
//!
//! Cached results never come here: the engine looks in the cache before asking for a slot.

use crate::progress::Progress;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Interactive units granted in a row, at most, while bulk units wait.
pub const INTERACTIVE_BURST: u32 = 3;
/// How long after the last interactive unit arrived one slot stays kept for the next.
pub const EDITING_WINDOW: Duration = Duration::from_secs(2);
/// How often a waiting unit looks at its progress (cancelled, client gone).
const WAIT_CHECK: Duration = Duration::from_millis(50);
/// Waiting times kept per class for the status (the most recent).
const WAIT_HISTORY: usize = 512;

/// What kind of work a unit is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Class {
    /// Someone is waiting on it now: a few parts, charts, one mesh.
    Interactive,
    /// Whole scenes, exports, imports, queued jobs.
    Bulk,
}

/// Who asks, how urgently, and what newer request would make it moot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ticket {
    /// The class of the work.
    pub class: Class,
    /// The client (a connection, a browser tab, a farm node), for fairness.
    pub client: Arc<str>,
    /// The request's supersede key and its generation ([`Scheduler::claim`]), if any.
    pub supersede: Option<(Arc<str>, u64)>,
}

impl Ticket {
    /// A ticket of `class` for `client`, superseding nothing.
    pub fn new(class: Class, client: &str) -> Ticket {
        Ticket {
            class,
            client: client.into(),
            supersede: None,
        }
    }
}

impl Default for Ticket {
    fn default() -> Ticket {
        Ticket::new(Class::Bulk, "")
    }
}

/// Why a unit did not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// A newer request with the same key arrived while this one waited.
    #[error("superseded by a newer request for the same parts")]
    Superseded,
    /// The work's progress said stop while it waited.
    #[error("cancelled while waiting for a worker")]
    Cancelled,
    /// Too many bulk requests wait already.
    #[error("the server is busy: {waiting} bulk requests are waiting (limit {limit}); retry in a few seconds")]
    Busy {
        /// Bulk requests admitted and not finished.
        waiting: usize,
        /// The limit.
        limit: usize,
    },
}

/// What the scheduler is doing, for status reports and logs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SchedulerStatus {
    /// Slots in all.
    pub slots: usize,
    /// Slots running a unit now.
    pub busy: usize,
    /// Units waiting, per class.
    pub queued_interactive: usize,
    /// See `queued_interactive`.
    pub queued_bulk: usize,
    /// Bulk requests admitted and not finished, and the limit.
    pub bulk_requests: usize,
    /// See `bulk_requests`.
    pub max_bulk_requests: usize,
    /// Waiting time of recent units, seconds, per class: median and 95th percentile.
    pub interactive_wait_p50: f64,
    /// See `interactive_wait_p50`.
    pub interactive_wait_p95: f64,
    /// See `interactive_wait_p50`.
    pub bulk_wait_p50: f64,
    /// See `interactive_wait_p50`.
    pub bulk_wait_p95: f64,
    /// Units run, superseded, and requests refused as busy, since the start.
    pub units_run: u64,
    /// See `units_run`.
    pub superseded: u64,
    /// See `units_run`.
    pub refused_busy: u64,
    /// Fraction of slot time spent running units since the start.
    pub utilization: f64,
}

struct Waiting {
    id: u64,
    ticket: Ticket,
}

/// Per class: clients in turn order, each with its units in arrival order.
#[derive(Default)]
struct Lane {
    turns: VecDeque<Arc<str>>,
    units: HashMap<Arc<str>, VecDeque<Waiting>>,
}

impl Lane {
    fn push(&mut self, w: Waiting) {
        let client = w.ticket.client.clone();
        let queue = self.units.entry(client.clone()).or_default();
        if queue.is_empty() {
            self.turns.push_back(client);
        }
        queue.push_back(w);
    }

    fn len(&self) -> usize {
        self.units.values().map(VecDeque::len).sum()
    }

    /// The next unit in client turn order.
    fn pop(&mut self) -> Option<Waiting> {
        let client = self.turns.pop_front()?;
        let queue = self.units.get_mut(&client)?;
        let w = queue.pop_front();
        if queue.is_empty() {
            self.units.remove(&client);
        } else {
            self.turns.push_back(client);
        }
        w
    }

    /// Takes out every unit for which `drop` is true.
    fn remove_where(&mut self, mut drop: impl FnMut(&Waiting) -> bool) -> Vec<u64> {
        let mut removed = Vec::new();
        for queue in self.units.values_mut() {
            queue.retain(|w| {
                let d = drop(w);
                if d {
                    removed.push(w.id);
                }
                !d
            });
        }
        self.units.retain(|_, q| !q.is_empty());
        let units = &self.units;
        self.turns.retain(|c| units.contains_key(c));
        removed
    }
}

#[derive(Default)]
struct State {
    free: usize,
    next_id: u64,
    interactive: Lane,
    bulk: Lane,
    /// Interactive grants in a row while bulk waited.
    burst: u32,
    /// When interactive work last arrived, and the slots in all (for the editing reserve).
    last_interactive: Option<Instant>,
    slots: usize,
    /// Units granted a slot and not yet started by their thread: id → granted.
    granted: HashMap<u64, ()>,
    /// Units dropped as superseded, for their threads to find.
    superseded: HashMap<u64, ()>,
    generations: HashMap<Arc<str>, u64>,
    bulk_requests: usize,
    waits_interactive: VecDeque<f64>,
    waits_bulk: VecDeque<f64>,
    units_run: u64,
    superseded_total: u64,
    refused_busy: u64,
    busy_seconds: f64,
}

/// The slots and their queue; cheap to clone (one shared state).
#[derive(Clone)]
pub struct Scheduler {
    shared: Arc<(Mutex<State>, Condvar)>,
    slots: usize,
    max_bulk_requests: usize,
    started: Instant,
}

impl std::fmt::Debug for Scheduler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scheduler")
            .field("slots", &self.slots)
            .finish()
    }
}

/// An admitted bulk request; dropping it makes room for the next.
pub struct Admission {
    scheduler: Option<Scheduler>,
}

impl Drop for Admission {
    fn drop(&mut self) {
        if let Some(s) = &self.scheduler {
            let mut state = s.lock();
            state.bulk_requests = state.bulk_requests.saturating_sub(1);
        }
    }
}

impl Scheduler {
    /// `slots` units at a time (at least one); at most `max_bulk_requests` bulk requests
    /// admitted at once.
    pub fn new(slots: usize, max_bulk_requests: usize) -> Scheduler {
        let slots = slots.max(1);
        Scheduler {
            shared: Arc::new((
                Mutex::new(State {
                    free: slots,
                    slots,
                    ..State::default()
                }),
                Condvar::new(),
            )),
            slots,
            max_bulk_requests: max_bulk_requests.max(1),
            started: Instant::now(),
        }
    }

    /// Slots in all.
    pub fn slots(&self) -> usize {
        self.slots
    }

    /// Bulk requests admitted at once, at most.
    pub fn max_bulk_requests(&self) -> usize {
        self.max_bulk_requests
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.shared.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Admits a request of `class`: interactive ones always, bulk ones while fewer than the
    /// limit are admitted. Keep the admission for the request's whole life.
    pub fn admit(&self, class: Class) -> Result<Admission, Refusal> {
        if class == Class::Interactive {
            return Ok(Admission { scheduler: None });
        }
        let mut state = self.lock();
        if state.bulk_requests >= self.max_bulk_requests {
            state.refused_busy += 1;
            return Err(Refusal::Busy {
                waiting: state.bulk_requests,
                limit: self.max_bulk_requests,
            });
        }
        state.bulk_requests += 1;
        Ok(Admission {
            scheduler: Some(self.clone()),
        })
    }

    /// Claims `key` for a new request: units of older requests with the same key that have
    /// not started are dropped as superseded. Returns the generation to put in the ticket.
    pub fn claim(&self, key: &str) -> (Arc<str>, u64) {
        let key: Arc<str> = key.into();
        let mut state = self.lock();
        let generation = state.generations.entry(key.clone()).or_insert(0);
        *generation += 1;
        let generation = *generation;
        let stale = |w: &Waiting| {
            w.ticket
                .supersede
                .as_ref()
                .is_some_and(|(k, g)| *k == key && *g < generation)
        };
        let mut dropped = state.interactive.remove_where(stale);
        dropped.extend(state.bulk.remove_where(stale));
        state.superseded_total += dropped.len() as u64;
        for id in dropped {
            state.superseded.insert(id, ());
        }
        drop(state);
        self.shared.1.notify_all();
        (key, generation)
    }

    /// Whether `ticket`'s request has been superseded by a newer claim of its key.
    pub fn is_superseded(&self, ticket: &Ticket) -> bool {
        let state = self.lock();
        ticket
            .supersede
            .as_ref()
            .is_some_and(|(k, g)| state.generations.get(k).is_some_and(|latest| latest > g))
    }

    /// Runs `work` in a slot, waiting for one as the policy above says. While waiting, a
    /// `progress` that says stop, or a newer claim of the ticket's key, ends the wait.
    pub fn run<T>(
        &self,
        ticket: &Ticket,
        progress: &Progress,
        work: impl FnOnce() -> T,
    ) -> Result<T, Refusal> {
        let ready = &self.shared.1;
        let mut state = self.lock();
        if ticket
            .supersede
            .as_ref()
            .is_some_and(|(k, g)| state.generations.get(k).is_some_and(|latest| latest > g))
        {
            state.superseded_total += 1;
            return Err(Refusal::Superseded);
        }
        let id = state.next_id;
        state.next_id += 1;
        let since = Instant::now();
        let waiting = Waiting {
            id,
            ticket: ticket.clone(),
        };
        match ticket.class {
            Class::Interactive => {
                state.last_interactive = Some(Instant::now());
                state.interactive.push(waiting);
            }
            Class::Bulk => state.bulk.push(waiting),
        }
        Self::dispatch(&mut state);
        loop {
            if state.granted.remove(&id).is_some() {
                break;
            }
            if state.superseded.remove(&id).is_some() {
                return Err(Refusal::Superseded);
            }
            if progress.should_stop() {
                let gone = |w: &Waiting| w.id == id;
                let mut removed = state.interactive.remove_where(gone);
                removed.extend(state.bulk.remove_where(gone));
                if removed.is_empty() {
                    // Granted meanwhile: give the slot back.
                    if state.granted.remove(&id).is_some() {
                        state.free += 1;
                        Self::dispatch(&mut state);
                        ready.notify_all();
                    }
                }
                return Err(Refusal::Cancelled);
            }
            state = ready
                .wait_timeout(state, WAIT_CHECK)
                .map(|(s, _)| s)
                .unwrap_or_else(|p| p.into_inner().0);
            // The editing reserve may have lapsed while nothing else happened.
            Self::dispatch(&mut state);
        }
        let wait = since.elapsed().as_secs_f64();
        let history = match ticket.class {
            Class::Interactive => &mut state.waits_interactive,
            Class::Bulk => &mut state.waits_bulk,
        };
        history.push_back(wait);
        if history.len() > WAIT_HISTORY {
            history.pop_front();
        }
        drop(state);

        // The slot is released even if `work` panics.
        struct Release<'a>(&'a Scheduler, Instant);
        impl Drop for Release<'_> {
            fn drop(&mut self) {
                let mut state = self.0.lock();
                state.free += 1;
                state.units_run += 1;
                state.busy_seconds += self.1.elapsed().as_secs_f64();
                Scheduler::dispatch(&mut state);
                drop(state);
                self.0.shared.1.notify_all();
            }
        }
        let _release = Release(self, Instant::now());
        Ok(work())
    }

    /// Grants free slots to waiting units, as the policy says.
    fn dispatch(state: &mut State) {
        while state.free > 0 {
            let bulk_waits = state.bulk.len() > 0;
            let take_bulk =
                bulk_waits && (state.interactive.len() == 0 || state.burst >= INTERACTIVE_BURST);
            let editing = state
                .last_interactive
                .is_some_and(|t| t.elapsed() < EDITING_WINDOW);
            if take_bulk
                && state.interactive.len() == 0
                && editing
                && state.slots >= 2
                && state.free == 1
            {
                // The last slot is kept for the next edit.
                break;
            }
            let next = if take_bulk {
                state.burst = 0;
                state.bulk.pop()
            } else {
                let w = state.interactive.pop();
                if w.is_some() && bulk_waits {
                    state.burst += 1;
                }
                w
            };
            let Some(w) = next else { break };
            state.free -= 1;
            state.granted.insert(w.id, ());
        }
    }

    /// What the scheduler is doing now.
    pub fn status(&self) -> SchedulerStatus {
        let state = self.lock();
        let quantiles = |waits: &VecDeque<f64>| {
            let mut v: Vec<f64> = waits.iter().copied().collect();
            v.sort_by(f64::total_cmp);
            let at = |q: f64| {
                v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                    .copied()
                    .unwrap_or(0.0)
            };
            (at(0.5), at(0.95))
        };
        let (ip50, ip95) = quantiles(&state.waits_interactive);
        let (bp50, bp95) = quantiles(&state.waits_bulk);
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        SchedulerStatus {
            slots: self.slots,
            busy: self.slots - state.free,
            queued_interactive: state.interactive.len(),
            queued_bulk: state.bulk.len(),
            bulk_requests: state.bulk_requests,
            max_bulk_requests: self.max_bulk_requests,
            interactive_wait_p50: ip50,
            interactive_wait_p95: ip95,
            bulk_wait_p50: bp50,
            bulk_wait_p95: bp95,
            units_run: state.units_run,
            superseded: state.superseded_total,
            refused_busy: state.refused_busy,
            utilization: (state.busy_seconds / (elapsed * self.slots as f64)).min(1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Holds the scheduler's only slot until `release` is sent, so tests can queue behind it.
    fn occupy(s: &Scheduler) -> (std::thread::JoinHandle<()>, std::sync::mpsc::Sender<()>) {
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let (started_tx, started) = std::sync::mpsc::channel::<()>();
        let s2 = s.clone();
        let h = std::thread::spawn(move || {
            s2.run(
                &Ticket::new(Class::Bulk, "holder"),
                &Progress::silent(),
                || {
                    started_tx.send(()).unwrap();
                    rx.recv().unwrap();
                },
            )
            .unwrap();
        });
        started.recv().unwrap();
        (h, tx)
    }

    fn wait_queued(s: &Scheduler, n: usize) {
        let until = Instant::now() + Duration::from_secs(10);
        while s.status().queued_interactive + s.status().queued_bulk < n {
            assert!(Instant::now() < until, "units did not queue");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Queues units (class, client, label) behind a held slot, releases it, and returns the
    /// order they ran in.
    fn order_of(units: &[(Class, &str, &'static str)]) -> Vec<&'static str> {
        let s = Scheduler::new(1, 100);
        let (holder, release) = occupy(&s);
        let order = Arc::new(Mutex::new(Vec::new()));
        let mut threads = Vec::new();
        for (k, &(class, client, label)) in units.iter().enumerate() {
            let (s2, order2) = (s.clone(), order.clone());
            let client = client.to_owned();
            threads.push(std::thread::spawn(move || {
                s2.run(&Ticket::new(class, &client), &Progress::silent(), || {
                    order2.lock().unwrap().push(label)
                })
                .unwrap();
            }));
            // Arrival order is the order given.
            wait_queued(&s, k + 1);
        }
        release.send(()).unwrap();
        holder.join().unwrap();
        for t in threads {
            t.join().unwrap();
        }
        Arc::try_unwrap(order).unwrap().into_inner().unwrap()
    }

    #[test]
    fn interactive_goes_first_but_bulk_gets_its_turn() {
        use Class::*;
        let order = order_of(&[
            (Bulk, "export", "b1"),
            (Bulk, "export", "b2"),
            (Interactive, "artist", "i1"),
            (Interactive, "artist", "i2"),
            (Interactive, "artist", "i3"),
            (Interactive, "artist", "i4"),
            (Interactive, "artist", "i5"),
        ]);
        assert_eq!(order, ["i1", "i2", "i3", "b1", "i4", "i5", "b2"]);
    }

    #[test]
    fn clients_take_turns_within_a_class() {
        use Class::*;
        let order = order_of(&[
            (Interactive, "flood", "f1"),
            (Interactive, "flood", "f2"),
            (Interactive, "flood", "f3"),
            (Interactive, "other", "o1"),
        ]);
        assert_eq!(order, ["f1", "o1", "f2", "f3"]);
    }

    #[test]
    fn a_newer_claim_drops_queued_units_of_the_older_request() {
        let s = Scheduler::new(1, 100);
        let (holder, release) = occupy(&s);
        let ran = Arc::new(AtomicUsize::new(0));
        let old = s.claim("tab-1/scene/part");
        let mut ticket = Ticket::new(Class::Interactive, "tab-1");
        ticket.supersede = Some(old);
        let (s2, ran2, t2) = (s.clone(), ran.clone(), ticket.clone());
        let waiter = std::thread::spawn(move || {
            s2.run(&t2, &Progress::silent(), || {
                ran2.fetch_add(1, Ordering::SeqCst)
            })
        });
        wait_queued(&s, 1);
        let newer = s.claim("tab-1/scene/part");
        assert!(s.is_superseded(&ticket));
        assert_eq!(waiter.join().unwrap(), Err(Refusal::Superseded));
        let mut fresh = Ticket::new(Class::Interactive, "tab-1");
        fresh.supersede = Some(newer);
        release.send(()).unwrap();
        holder.join().unwrap();
        assert!(s.run(&fresh, &Progress::silent(), || ()).is_ok());
        assert_eq!(
            ran.load(Ordering::SeqCst),
            0,
            "the superseded unit never ran"
        );
        assert_eq!(s.status().superseded, 1);
    }

    #[test]
    fn a_cancelled_wait_ends_and_frees_nothing_it_did_not_hold() {
        let s = Scheduler::new(1, 100);
        let (holder, release) = occupy(&s);
        let progress = Progress::silent();
        let (s2, p2) = (s.clone(), progress.clone());
        let waiter = std::thread::spawn(move || s2.run(&Ticket::default(), &p2, || ()));
        wait_queued(&s, 1);
        progress.cancel();
        assert_eq!(waiter.join().unwrap(), Err(Refusal::Cancelled));
        assert_eq!(s.status().queued_bulk, 0);
        release.send(()).unwrap();
        holder.join().unwrap();
        assert_eq!(s.status().busy, 0);
    }

    #[test]
    fn bulk_admission_is_bounded() {
        let s = Scheduler::new(2, 2);
        let a = s.admit(Class::Bulk).unwrap();
        let _b = s.admit(Class::Bulk).unwrap();
        assert!(matches!(
            s.admit(Class::Bulk),
            Err(Refusal::Busy { limit: 2, .. })
        ));
        assert!(s.admit(Class::Interactive).is_ok());
        drop(a);
        assert!(s.admit(Class::Bulk).is_ok());
        assert_eq!(s.status().refused_busy, 1);
    }

    #[test]
    fn while_people_edit_bulk_leaves_a_slot_free() {
        let s = Scheduler::new(2, 100);
        // An edit just happened.
        s.run(
            &Ticket::new(Class::Interactive, "artist"),
            &Progress::silent(),
            || (),
        )
        .unwrap();
        let running = Arc::new(AtomicUsize::new(0));
        let most = Arc::new(AtomicUsize::new(0));
        let threads: Vec<_> = (0..3)
            .map(|_| {
                let (s, running, most) = (s.clone(), running.clone(), most.clone());
                std::thread::spawn(move || {
                    s.run(
                        &Ticket::new(Class::Bulk, "export"),
                        &Progress::silent(),
                        || {
                            let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                            most.fetch_max(now, Ordering::SeqCst);
                            std::thread::sleep(Duration::from_millis(100));
                            running.fetch_sub(1, Ordering::SeqCst);
                        },
                    )
                    .unwrap();
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(
            most.load(Ordering::SeqCst),
            1,
            "one slot stayed free for edits"
        );
        // Once editing has paused, bulk takes every slot again.
        std::thread::sleep(EDITING_WINDOW);
        let most = Arc::new(AtomicUsize::new(0));
        let running = Arc::new(AtomicUsize::new(0));
        let threads: Vec<_> = (0..2)
            .map(|_| {
                let (s, running, most) = (s.clone(), running.clone(), most.clone());
                std::thread::spawn(move || {
                    s.run(
                        &Ticket::new(Class::Bulk, "export"),
                        &Progress::silent(),
                        || {
                            let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                            most.fetch_max(now, Ordering::SeqCst);
                            std::thread::sleep(Duration::from_millis(200));
                            running.fetch_sub(1, Ordering::SeqCst);
                        },
                    )
                    .unwrap();
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(most.load(Ordering::SeqCst), 2);
    }
}
