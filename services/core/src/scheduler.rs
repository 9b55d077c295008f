//! Which queued job or session a worker takes next, behind one [`Scheduler`] trait: [`Fifo`]
//! (the simulation service) and [`FairShare`] (the shared lab's board: live jobs first, then
//! priority, then the owner who used the least board time over a sliding window, then age). A
//! session waits in the same line as the jobs, after those queued before it.

use crate::store::{now_ms, Claimed, HeldSession, Queued, Store, StoreError};
use s2_proto::service::{JobState, Target};
use std::time::Duration;

/// What a worker takes from the queue.
pub enum Claim {
    /// A job to run (boxed: a claimed job carries its whole spec).
    Job(Box<Claimed>),
    /// A session to hold, running its runs until it closes.
    Session(HeldSession),
}

/// Which queued job a worker runs next.
pub trait Scheduler: Send + Sync {
    /// The queued jobs and sessions a worker serving `serves` may take, in the order it would
    /// take them.
    fn order(&self, store: &Store, serves: &[Target]) -> Result<Vec<Queued>, StoreError>;

    /// Claim the first of [`Scheduler::order`] for the worker of `runs_on`; a job starts in
    /// state `first`.
    fn next(
        &self,
        store: &Store,
        serves: &[Target],
        first: JobState,
        runs_on: Target,
    ) -> Result<Option<Claim>, StoreError> {
        match self.order(store, serves)?.first() {
            Some(queued) if queued.session => Ok(store.grant_session(&queued.id, runs_on)?.map(Claim::Session)),
            Some(job) => Ok(store.claim_id(&job.id, first)?.map(|claimed| Claim::Job(Box::new(claimed)))),
            None => Ok(None),
        }
    }
}

/// The queued jobs and sessions `serves` may take, live jobs first, then by age (a job before
/// a session queued after it).
fn queue(store: &Store, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
    let mut queued = store.queued(serves)?;
    queued.extend(store.queued_sessions(serves)?);
    queued.sort_by(|a, b| b.live.cmp(&a.live).then(a.seq.cmp(&b.seq)).then(a.session.cmp(&b.session)));
    Ok(queued)
}

/// First in, first out (live jobs first: a robot is waiting).
pub struct Fifo;

impl Scheduler for Fifo {
    fn order(&self, store: &Store, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
        queue(store, serves)
    }
}

/// Live jobs first, then priority, then least recent board usage, then age.
pub struct FairShare {
    /// How far back usage counts.
    pub window: Duration,
}

impl Default for FairShare {
    fn default() -> Self {
        FairShare { window: Duration::from_secs(3600) }
    }
}

impl Scheduler for FairShare {
    fn order(&self, store: &Store, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
        let usage = store.usage_since(now_ms().saturating_sub(self.window.as_millis() as u64))?;
        let mut queued = queue(store, serves)?;
        let used = |owner: &str| usage.get(owner).copied().unwrap_or(0);
        // Stable: equal keys keep the queue's order.
        queued.sort_by(|a, b| {
            b.live.cmp(&a.live).then(b.priority.cmp(&a.priority)).then(used(&a.owner).cmp(&used(&b.owner)))
        });
        Ok(queued)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2_proto::codec;

    fn job() -> s2_proto::Job {
        codec::job_from_json(include_str!("../../../examples/self_exciting.json")).unwrap()
    }

    fn store() -> Store {
        Store::open(std::path::Path::new(":memory:")).unwrap()
    }

    /// Run the next job for `ms` milliseconds of board time; returns its owner.
    fn run_next(store: &Store, scheduler: &FairShare, ms: u64) -> Option<String> {
        let Claim::Job(claimed) =
            scheduler.next(store, &[Target::Board, Target::Any], JobState::Mapping, Target::Board).unwrap()?
        else {
            panic!("a session was granted")
        };
        store.set_runs_on(&claimed.id, Target::Board).unwrap();
        std::thread::sleep(Duration::from_millis(ms));
        store.transition(&claimed.id, JobState::Completed, None, None).unwrap();
        Some(store.status(&claimed.id).unwrap().unwrap().owner)
    }

    #[test]
    fn a_user_who_floods_the_queue_does_not_starve_another() {
        let (store, scheduler) = (store(), FairShare::default());
        for k in 0..6 {
            store.submit(&format!("a{k}"), "ada", Target::Board, 0, &job()).unwrap();
        }
        store.submit("b0", "bob", Target::Board, 0, &job()).unwrap();
        store.submit("b1", "bob", Target::Board, 0, &job()).unwrap();
        let order: Vec<String> = std::iter::from_fn(|| run_next(&store, &scheduler, 15)).collect();
        // Ada was first in line; then Bob has used less; after one job each they are even
        // (whoever's clock ran a millisecond longer waits), so Bob's second job comes third or
        // fourth — not behind all of Ada's six.
        let bob: Vec<usize> = order.iter().enumerate().filter(|(_, o)| *o == "bob").map(|(i, _)| i).collect();
        assert_eq!(order.len(), 8);
        assert_eq!(order[0], "ada");
        assert_eq!(bob[0], 1, "{order:?}");
        assert!(bob[1] <= 3, "{order:?}");
    }

    #[test]
    fn priority_comes_before_fair_share_and_age_breaks_ties() {
        let (store, scheduler) = (store(), FairShare::default());
        store.submit("c0", "cy", Target::Board, 0, &job()).unwrap();
        store.submit("a0", "ada", Target::Board, 0, &job()).unwrap();
        store.submit("b0", "bob", Target::Board, 0, &job()).unwrap();
        assert_eq!(run_next(&store, &scheduler, 30).as_deref(), Some("cy"));
        store.submit("c1", "cy", Target::Board, 5, &job()).unwrap();
        store.submit("a1", "ada", Target::Board, 1, &job()).unwrap();
        // c1 (priority 5), a1 (priority 1), then the priority-0 jobs: ada and bob have no usage,
        // ada's job is older; then bob.
        let order: Vec<String> = std::iter::from_fn(|| run_next(&store, &scheduler, 5)).collect();
        assert_eq!(order, ["cy", "ada", "bob", "ada"]);
    }

    #[test]
    fn usage_counts_only_board_time_inside_the_window() {
        let store = store();
        for (id, owner) in [("old", "ada"), ("long", "bob"), ("new", "cy")] {
            store.submit(id, owner, Target::Board, 0, &job()).unwrap();
            store.set_runs_on(id, Target::Board).unwrap();
        }
        store.transition("old", JobState::Mapping, None, None).unwrap();
        store.transition("long", JobState::Mapping, None, None).unwrap();
        std::thread::sleep(Duration::from_millis(30));
        store.transition("old", JobState::Failed, None, None).unwrap();
        std::thread::sleep(Duration::from_millis(30));
        let since = now_ms();
        store.transition("new", JobState::Mapping, None, None).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        store.transition("new", JobState::Completed, None, None).unwrap();
        let (usage, total) = (store.usage_since(since).unwrap(), now_ms() - since);
        // Ada's attempt ended before the window; Bob's, still running, counts from its start.
        assert!(!usage.contains_key("ada"), "{usage:?}");
        assert!((20..=total).contains(&usage["bob"]), "{usage:?} over {total} ms");
        assert!((20..=total).contains(&usage["cy"]), "{usage:?} over {total} ms");
        assert!(store.usage_since(0).unwrap()["ada"] >= 30);
    }

    #[test]
    fn the_board_busy_share_per_window_is_its_attempts_time_in_that_window() {
        let store = store();
        store.submit("a", "ada", Target::Board, 0, &job()).unwrap();
        store.set_runs_on("a", Target::Board).unwrap();
        store.transition("a", JobState::Mapping, None, None).unwrap();
        std::thread::sleep(Duration::from_millis(60));
        store.transition("a", JobState::Completed, None, None).unwrap();
        let busy = store.board_busy(10_000, 6).unwrap();
        assert_eq!(busy.len(), 6);
        // 60 ms of a 10 s window, all in the newest one.
        assert!(busy[..5].iter().all(|&b| b == 0.0), "{busy:?}");
        assert!((0.006..0.02).contains(&busy[5]), "{busy:?}");
        // A window shorter than the attempt is full, never more.
        let short = store.board_busy(20, 1_000).unwrap();
        assert!(short.iter().all(|&b| (0.0..=1.0).contains(&b)), "{short:?}");
        assert!(short.iter().filter(|&&b| b > 0.99).count() >= 1, "{short:?}");
    }

    #[test]
    fn usage_outside_the_window_is_forgotten() {
        let (store, scheduler) = (store(), FairShare { window: Duration::from_millis(40) });
        store.submit("a0", "ada", Target::Board, 0, &job()).unwrap();
        assert_eq!(run_next(&store, &scheduler, 20).as_deref(), Some("ada"));
        store.submit("a1", "ada", Target::Board, 0, &job()).unwrap();
        store.submit("b0", "bob", Target::Board, 0, &job()).unwrap();
        assert_eq!(
            scheduler.next(&store, &[Target::Board], JobState::Mapping, Target::Board).unwrap().map(|c| match c {
                Claim::Job(job) => job.id,
                Claim::Session(session) => session.id,
            }),
            Some("b0".to_string())
        );
        store.transition("b0", JobState::Queued, None, None).unwrap();
        std::thread::sleep(Duration::from_millis(60));
        // Ada's 20 ms have left the 40 ms window: her older job goes first again.
        assert_eq!(run_next(&store, &scheduler, 1).as_deref(), Some("ada"));
        assert!(store.usage_since(0).unwrap()["ada"] >= 20);
    }
}
