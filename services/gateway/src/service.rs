//! The job service: accepts jobs into the durable store, runs them on worker threads, one board
//! run at a time (FIFO behind the `claim` query), streams batches into the store as they come.

use crate::runner::{Progress, RunError, Runner, MAX_ATTEMPTS};
use crate::store::{Claimed, Queued, Store, StoreError};
use s2_proto::service::{JobState, JobStatus, Target};
use s2_proto::{validate, Job, Limits, SpecErrors, SpikeBatch};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// Per-owner limits of a shared service; `None` is unlimited.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Quotas {
    pub max_queued_per_user: Option<u32>,
    pub max_steps_per_job: Option<u32>,
    /// Board time per owner over the last 24 hours.
    pub board_seconds_per_day: Option<u64>,
}

#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    #[error("invalid job:\n{0}")]
    Invalid(SpecErrors),
    #[error("{quota} exceeded: {message}")]
    Quota { quota: &'static str, message: String },
    #[error("this service does not run {0} jobs")]
    WrongTarget(&'static str),
    #[error(transparent)]
    Store(#[from] StoreError),
}

#[derive(Debug, thiserror::Error)]
pub enum CancelError {
    #[error("no job {0}")]
    NotFound(String),
    #[error("job {id} has already ended ({state})")]
    Ended { id: String, state: &'static str },
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Which queued job a worker runs next. The shared-lab scheduler (priorities, fair share,
/// quotas) implements this; the default takes the oldest job first.
pub trait Scheduler: Send + Sync {
    /// The queued jobs a worker serving `serves` may take, in the order it would take them.
    fn order(&self, store: &Store, serves: &[Target]) -> Result<Vec<Queued>, StoreError>;

    /// Claim the first job of [`Scheduler::order`].
    fn next(&self, store: &Store, serves: &[Target], first: JobState) -> Result<Option<Claimed>, StoreError> {
        match self.order(store, serves)?.first() {
            Some(job) => store.claim_id(&job.id, first),
            None => Ok(None),
        }
    }
}

/// First in, first out.
pub struct Fifo;

impl Scheduler for Fifo {
    fn order(&self, store: &Store, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
        store.queued(serves)
    }
}

/// What the service tells its observers (the zenoh API publishes these).
pub enum Event<'a> {
    Batch(&'a str, &'a SpikeBatch),
    State(&'a JobStatus),
}

type Tap = Box<dyn Fn(Event) + Send + Sync>;

pub struct Service {
    pub name: String,
    pub store: Store,
    runners: Vec<(Arc<dyn Runner>, Vec<Target>)>,
    scheduler: Box<dyn Scheduler>,
    quotas: Quotas,
    limits: Limits,
    cancels: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Wakes idle workers on a new job.
    work: (Mutex<u64>, Condvar),
    /// Bumped whenever a batch or a state is stored; streams wait on it.
    pub changes: tokio::sync::watch::Sender<u64>,
    next_id: AtomicU64,
    shutdown: AtomicBool,
    tap: std::sync::OnceLock<Tap>,
}

impl Service {
    /// `runners` pairs each runner with the submission targets it takes.
    pub fn new(name: &str, store: Store, runners: Vec<(Arc<dyn Runner>, Vec<Target>)>) -> Arc<Service> {
        Service::with_scheduler(name, store, runners, Box::new(Fifo), Quotas::default())
    }

    pub fn with_scheduler(
        name: &str,
        store: Store,
        runners: Vec<(Arc<dyn Runner>, Vec<Target>)>,
        scheduler: Box<dyn Scheduler>,
        quotas: Quotas,
    ) -> Arc<Service> {
        Arc::new(Service {
            name: name.into(),
            store,
            runners,
            scheduler,
            quotas,
            limits: Limits::default(),
            cancels: Mutex::new(HashMap::new()),
            work: (Mutex::new(0), Condvar::new()),
            changes: tokio::sync::watch::channel(0).0,
            next_id: AtomicU64::new(0),
            shutdown: AtomicBool::new(false),
            tap: std::sync::OnceLock::new(),
        })
    }

    /// A job's status with, while it is queued, its place in its runner's queue and an ETA.
    pub fn status(&self, id: &str) -> Result<Option<JobStatus>, StoreError> {
        let Some(mut status) = self.store.status(id)? else { return Ok(None) };
        self.place(std::slice::from_mut(&mut status))?;
        Ok(Some(status))
    }

    /// Jobs (as [`Store::list`]) with queue places filled in.
    pub fn list(&self, owner: Option<&str>, state: Option<JobState>) -> Result<Vec<JobStatus>, StoreError> {
        let mut list = self.store.list(None, owner, state)?;
        self.place(&mut list)?;
        Ok(list)
    }

    fn place(&self, jobs: &mut [JobStatus]) -> Result<(), StoreError> {
        if !jobs.iter().any(|j| j.state == JobState::Queued) {
            return Ok(());
        }
        for (runner, targets) in &self.runners {
            let order = self.scheduler.order(&self.store, targets)?;
            let (mean, running_for) = self.store.run_times(runner.target())?;
            for job in jobs.iter_mut().filter(|j| j.state == JobState::Queued && targets.contains(&j.target)) {
                if let Some(k) = order.iter().position(|q| q.id == job.id) {
                    job.queue_position = Some(k as u32 + 1);
                    job.eta_ms = mean.map(|m| m * k as u64 + running_for.map_or(0, |r| m.saturating_sub(r)));
                }
            }
        }
        Ok(())
    }

    /// What each runner reports about itself (for `/v1/board`).
    pub fn runners(&self) -> Vec<serde_json::Value> {
        self.runners
            .iter()
            .map(|(runner, targets)| {
                serde_json::json!({
                    "runs": runner.target().name(),
                    "takes": targets.iter().map(|t| t.name()).collect::<Vec<_>>(),
                    "status": runner.status(),
                })
            })
            .collect()
    }

    pub fn serves(&self, target: Target) -> bool {
        self.runners.iter().any(|(_, targets)| targets.contains(&target))
    }

    fn changed(&self) {
        self.changes.send_modify(|n| *n += 1);
    }

    /// Observe batches and state changes (set once).
    pub fn set_tap(&self, tap: Tap) {
        let _ = self.tap.set(tap);
    }

    /// A job's state changed: wake streams and tell the observer.
    fn job_changed(&self, id: &str) {
        self.changed();
        if let Some(tap) = self.tap.get() {
            if let Ok(Some(status)) = self.status(id) {
                tap(Event::State(&status));
            }
        }
    }

    /// Validate and store a job; it is durable when this returns.
    pub fn submit(&self, owner: &str, target: Target, priority: i32, job: &Job) -> Result<String, SubmitError> {
        if !self.serves(target) {
            return Err(SubmitError::WrongTarget(target.name()));
        }
        validate(job, &self.limits).map_err(SubmitError::Invalid)?;
        self.check_quotas(owner, target, job)?;
        let id = format!("{:x}-{:04x}", crate::store::now_ms(), self.next_id.fetch_add(1, Ordering::SeqCst) & 0xFFFF);
        self.store.submit(&id, owner, target, priority, job)?;
        let (lock, condvar) = &self.work;
        *lock.lock().unwrap() += 1;
        condvar.notify_all();
        self.job_changed(&id);
        Ok(id)
    }

    /// Refuse a submission that would break one of the owner's quotas, saying when it refills.
    fn check_quotas(&self, owner: &str, target: Target, job: &Job) -> Result<(), SubmitError> {
        let q = &self.quotas;
        if let Some(max) = q.max_steps_per_job.filter(|&max| job.run.steps > max) {
            return Err(SubmitError::Quota {
                quota: "max_steps_per_job",
                message: format!("the job has {} steps; at most {max} are allowed per job", job.run.steps),
            });
        }
        if let Some(max) = q.max_queued_per_user {
            let queued = self.store.counts(Some(owner))?.get(&JobState::Queued).copied().unwrap_or(0) as u32;
            if queued >= max {
                return Err(SubmitError::Quota {
                    quota: "max_queued_per_user",
                    message: format!("{owner:?} has {queued} queued jobs (at most {max}); it refills as they start"),
                });
            }
        }
        if let Some(seconds) = q.board_seconds_per_day.filter(|_| target != Target::Sim) {
            const DAY_MS: u64 = 24 * 3600 * 1000;
            let used = self.store.usage_since(crate::store::now_ms().saturating_sub(DAY_MS))?;
            let used_ms = used.get(owner).copied().unwrap_or(0);
            if used_ms >= seconds * 1000 {
                return Err(SubmitError::Quota {
                    quota: "board_seconds_per_day",
                    message: format!(
                        "{owner:?} used {:.1} board-seconds in the last 24 h (at most {seconds}); it refills as that time leaves the 24-hour window",
                        used_ms as f64 / 1000.0
                    ),
                });
            }
        }
        Ok(())
    }

    pub fn cancel(&self, id: &str) -> Result<JobStatus, CancelError> {
        let state = self.store.state(id)?.ok_or_else(|| CancelError::NotFound(id.into()))?;
        if state.is_terminal() {
            return Err(CancelError::Ended { id: id.into(), state: state.name() });
        }
        if state == JobState::Queued {
            self.store.transition(id, JobState::Cancelled, Some("cancelled"), Some("cancelled before it ran"))?;
        } else if let Some(flag) = self.cancels.lock().unwrap().get(id) {
            flag.store(true, Ordering::SeqCst);
        }
        self.job_changed(id);
        self.status(id)?.ok_or_else(|| CancelError::NotFound(id.into()))
    }

    /// Requeue what a crash interrupted, then start one worker thread per runner.
    pub fn start(self: &Arc<Self>) -> Result<Vec<String>, StoreError> {
        let requeued = self.store.requeue_interrupted()?;
        for (index, _) in self.runners.iter().enumerate() {
            let service = self.clone();
            std::thread::Builder::new()
                .name(format!("{}-worker-{index}", self.name))
                .spawn(move || service.work_loop(index))
                .expect("spawn worker");
        }
        Ok(requeued)
    }

    pub fn stop(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
        self.work.1.notify_all();
    }

    fn work_loop(&self, index: usize) {
        let (runner, targets) = &self.runners[index];
        let first = if runner.target() == Target::Board { JobState::Mapping } else { JobState::Running };
        while !self.shutdown.load(Ordering::SeqCst) {
            match self.scheduler.next(&self.store, targets, first) {
                Ok(Some(claimed)) => self.execute(runner.as_ref(), claimed),
                Ok(None) => {
                    let (lock, condvar) = &self.work;
                    let guard = lock.lock().unwrap();
                    let _ = condvar.wait_timeout(guard, Duration::from_millis(200));
                }
                Err(error) => {
                    tracing::error!(%error, "claiming a job");
                    std::thread::sleep(Duration::from_millis(500));
                }
            }
        }
    }

    fn execute(&self, runner: &dyn Runner, claimed: Claimed) {
        let id = claimed.id;
        let flag = Arc::new(AtomicBool::new(false));
        self.cancels.lock().unwrap().insert(id.clone(), flag.clone());
        let _ = self.store.set_runs_on(&id, runner.target());
        let span = tracing::info_span!("job", id = %id, target = runner.target().name(), attempt = claimed.attempts);
        let _entered = span.enter();
        tracing::info!("started");
        let mut progress = Report { service: self, id: &id, cancel: &flag, first: true };
        let outcome = runner.run(&claimed.job, &mut progress);
        self.cancels.lock().unwrap().remove(&id);
        let stored = match outcome {
            Ok(result) => self.store.complete(&id, &result).map(|hash| tracing::info!(%hash, "completed")),
            Err(RunError { reason: "cancelled", message, .. }) => {
                self.store.transition(&id, JobState::Cancelled, Some("cancelled"), Some(&message))
            }
            Err(RunError { retryable: true, message, reason }) if claimed.attempts < MAX_ATTEMPTS => {
                tracing::warn!(reason, %message, "attempt failed; requeued");
                let (lock, condvar) = &self.work;
                *lock.lock().unwrap() += 1;
                condvar.notify_all();
                self.store.transition(&id, JobState::Queued, Some(reason), Some(&message))
            }
            Err(RunError { reason, message, .. }) => {
                tracing::warn!(reason, %message, "failed");
                let message = format!("{message} (after {} attempt(s))", claimed.attempts);
                self.store.transition(&id, JobState::Failed, Some(reason), Some(&message))
            }
        };
        if let Err(error) = stored {
            tracing::error!(%error, "recording the outcome");
        }
        self.job_changed(&id);
    }
}

struct Report<'a> {
    service: &'a Service,
    id: &'a str,
    cancel: &'a AtomicBool,
    first: bool,
}

impl Progress for Report<'_> {
    fn phase(&mut self, state: JobState) {
        // The claim already recorded the first phase.
        if std::mem::take(&mut self.first) && matches!(state, JobState::Mapping | JobState::Running) {
            return;
        }
        if let Err(error) = self.service.store.transition(self.id, state, None, None) {
            tracing::error!(%error, "recording a phase");
        }
        self.service.job_changed(self.id);
    }

    fn batch(&mut self, batch: &SpikeBatch) {
        if let Err(error) = self.service.store.put_batch(self.id, batch) {
            tracing::error!(%error, "storing a batch");
        }
        self.service.changed();
        if let Some(tap) = self.service.tap.get() {
            tap(Event::Batch(self.id, batch));
        }
    }

    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::SimRunner;
    use s2_proto::codec;

    #[test]
    fn quotas_refuse_with_the_quota_named() {
        let store = Store::open(std::path::Path::new(":memory:")).unwrap();
        let runner: Arc<dyn Runner> = Arc::new(SimRunner);
        let quotas = Quotas { max_queued_per_user: Some(2), max_steps_per_job: Some(100), board_seconds_per_day: None };
        // Not started: submitted jobs stay queued.
        let service = Service::with_scheduler("test", store, vec![(runner, vec![Target::Sim])], Box::new(Fifo), quotas);
        let job: Job = codec::job_from_json(include_str!("../../../examples/self_exciting.json")).unwrap();
        service.submit("ada", Target::Sim, 0, &job).unwrap();
        service.submit("ada", Target::Sim, 0, &job).unwrap();
        let error = service.submit("ada", Target::Sim, 0, &job).unwrap_err();
        assert!(matches!(error, SubmitError::Quota { quota: "max_queued_per_user", .. }), "{error}");
        service.submit("bob", Target::Sim, 0, &job).unwrap();
        let mut long = job.clone();
        long.run.steps = 101;
        let error = service.submit("bob", Target::Sim, 0, &long).unwrap_err().to_string();
        assert!(error.starts_with("max_steps_per_job exceeded: the job has 101 steps"), "{error}");
    }
}
