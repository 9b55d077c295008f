//! The job service: the requests of both APIs. Every request names who asks ([`Identity`]):
//! users reach only their own jobs, admins all jobs and the admin actions. Submissions are
//! validated and stored before they are answered; the workers (`worker.rs`) run them.

use crate::auth::{Auth, Identity};
use crate::error::ServiceError;
use crate::events::{Events, JobEvent, JobRef};
use crate::live::LiveLink;
use crate::metrics::{Metrics, ServiceView};
use crate::quota::Quotas;
use crate::routing::{Routing, RunnerTargets};
use crate::scheduler::{Fifo, Scheduler};
use crate::store::{now_ms, Store, StoreError};
use s2_board::board::BoardKind;
use s2_board::mapper::MapOptions;
use s2_proto::live::{Live, LiveMessage};
use s2_proto::mapping::{MapRequest, MappingReport};
use s2_proto::service::{
    AdminAction, AdminState, ChipLimits, JobState, JobStatus, LabSession, LabView, OwnerUsage, QueueEntry, Reason,
    ServiceDescription, Submission, Target, LAB_QUEUE_ENTRIES,
};
use s2_proto::{validate, Job, Limits, SpikeBatch};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// How a service is set up beyond its runners.
pub struct Settings {
    /// The order in which workers take queued jobs.
    pub scheduler: Box<dyn Scheduler>,
    /// The service's quotas, under the tokens file's group and user quotas.
    pub quotas: Quotas,
    /// Who may call.
    pub auth: Auth,
    /// Board faults in a row that quarantine the board.
    pub quarantine_after: u32,
    /// Longest wall time of a live job.
    pub max_live: Option<Duration>,
    /// A session's run under way at the session's time limit is cancelled (else it completes).
    pub session_limit_cancels_run: bool,
    /// How long ended jobs are kept (unless pinned); `None` keeps them until their owner's
    /// store use passes its quota.
    pub retention: Option<Duration>,
    /// The service's name in the lab (unique among the services sharing its store); `None`:
    /// the service's own name.
    pub lab_name: Option<String>,
}

impl Default for Settings {
    /// FIFO, no quotas, one random admin token (see [`Auth::local_token`]), quarantine after 3.
    fn default() -> Self {
        Settings {
            scheduler: Box::new(Fifo),
            quotas: Quotas::default(),
            auth: Auth::single(s2_client::token::new_token(), Identity::admin("local")),
            quarantine_after: 3,
            max_live: None,
            session_limit_cancels_run: false,
            retention: Some(crate::config::DEFAULT_RETENTION),
            lab_name: None,
        }
    }
}

/// A job service: its store, runners, scheduler and the state its workers share.
pub struct Service {
    /// The service's name (`s2-gateway`, `s2-sim`), in logs and metrics.
    pub name: String,
    /// The durable job store.
    pub store: Store,
    /// Who may call.
    pub auth: Auth,
    /// Every job's outputs, to followers and the zenoh publisher.
    pub events: Arc<Events>,
    /// What the service counts as it runs.
    pub metrics: Metrics,
    pub(crate) routing: Routing,
    pub(crate) scheduler: Box<dyn Scheduler>,
    quotas: Quotas,
    limits: Limits,
    pub(crate) max_live: Option<Duration>,
    pub(crate) session_limit_cancels_run: bool,
    pub(crate) retention: Option<Duration>,
    /// The service's name in the lab.
    pub(crate) lab_name: String,
    /// Cancellation flags of the running jobs.
    pub(crate) cancels: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Wakes idle workers on a new job or an admin action.
    pub(crate) work: (Mutex<u64>, Condvar),
    next_id: AtomicU64,
    pub(crate) shutdown: AtomicBool,
    pub(crate) paused: AtomicBool,
    /// Read by a worker from its pause check to its last claim, written by a pause.
    pub(crate) claim_gate: std::sync::RwLock<()>,
    draining: AtomicBool,
    /// Live jobs since the service started (their counters outlive the run).
    lives: Mutex<HashMap<String, Arc<LiveLink>>>,
    /// The lab as an admin sees it, and when it was taken: every caller's view within
    /// [`LAB_VIEW_AGE`] is made from it, so followers of the lab cost the store nothing more.
    lab_view: Mutex<Option<(std::time::Instant, LabView)>>,
}

/// How old the lab's view may be when a caller asks for it.
const LAB_VIEW_AGE: Duration = Duration::from_secs(1);

mod lab;
#[cfg(test)]
mod session_tests;
mod sessions;
mod submit;
#[cfg(test)]
mod tests;

pub(crate) use submit::MAX_LIVE_SEQGEN_NODES;

impl Service {
    /// A service with default [`Settings`]; `runners` pairs each runner with the submission
    /// targets it takes.
    pub fn new(name: &str, store: Store, runners: Vec<RunnerTargets>) -> Arc<Service> {
        Service::with(name, store, runners, Settings::default())
    }

    /// A service with `settings`.
    pub fn with(name: &str, store: Store, mut runners: Vec<RunnerTargets>, settings: Settings) -> Arc<Service> {
        let lab_name = settings.lab_name.unwrap_or_else(|| name.to_string());
        // A board's runner also takes the jobs that name its board (a name the lab refuses
        // stops the service at its start, in `Store::join`).
        if let Ok(own) = s2_proto::service::MemberName::new(&lab_name) {
            for (runner, targets) in &mut runners {
                if runner.target() == Target::Board {
                    targets.push(Target::OnBoard(own));
                }
            }
        }
        let routing = Routing::new(runners, settings.quarantine_after);
        Arc::new(Service {
            metrics: Metrics::new(name, routing.serves(Target::Board)),
            name: name.into(),
            store,
            auth: settings.auth,
            events: Arc::new(Events::default()),
            routing,
            scheduler: settings.scheduler,
            // No job writes without bound, whatever the configuration leaves out.
            quotas: settings.quotas.over(&Quotas::DEFAULT_OUTPUT),
            limits: Limits::default(),
            max_live: settings.max_live,
            session_limit_cancels_run: settings.session_limit_cancels_run,
            retention: settings.retention,
            lab_name,
            cancels: Mutex::new(HashMap::new()),
            work: (Mutex::new(0), Condvar::new()),
            next_id: AtomicU64::new(random_u16() as u64),
            shutdown: AtomicBool::new(false),
            paused: AtomicBool::new(false),
            claim_gate: std::sync::RwLock::new(()),
            draining: AtomicBool::new(false),
            lives: Mutex::new(HashMap::new()),
            lab_view: Mutex::new(None),
        })
    }

    /// A job's status as `who` may see it: with, while queued, its place in its runner's queue
    /// and an ETA. Another user's job is not found.
    pub fn status(&self, who: &Identity, id: &str) -> Result<JobStatus, ServiceError> {
        match self.status_of(id)? {
            Some(status) if who.may_see(&status.owner) => Ok(status),
            _ => Err(ServiceError::NotFound(id.into())),
        }
    }

    pub(crate) fn status_of(&self, id: &str) -> Result<Option<JobStatus>, StoreError> {
        let Some(mut status) = self.store.status(id)? else { return Ok(None) };
        self.annotate(std::slice::from_mut(&mut status))?;
        Ok(Some(status))
    }

    /// What the store does not know: queued jobs' places and ETAs, live jobs' counters.
    fn annotate(&self, jobs: &mut [JobStatus]) -> Result<(), StoreError> {
        self.place(jobs)?;
        let lives = self.lives.lock().unwrap();
        for job in jobs {
            job.live = lives.get(&job.id).map(|link| link.counters());
        }
        Ok(())
    }

    fn place(&self, jobs: &mut [JobStatus]) -> Result<(), StoreError> {
        if !jobs.iter().any(|j| j.state == JobState::Queued) {
            return Ok(());
        }
        for index in 0..self.routing.len() {
            let takes = self.routing.takes(index);
            let order = self.scheduler.order(&self.store, &takes)?;
            let (mean, running_for) = self.store.run_times(self.routing.runner(index).target())?;
            for job in jobs.iter_mut().filter(|j| j.state == JobState::Queued && takes.contains(&j.target)) {
                if let Some(k) = order.iter().position(|q| q.id == job.id) {
                    job.queue_position = Some(k as u32 + 1);
                    job.eta_ms = eta(mean, running_for, k);
                }
            }
        }
        Ok(())
    }

    /// Live job `id`'s link: made at submission (or when the service starts, for a job queued
    /// before a restart), so that inputs sent while the job waits in the queue are kept for its
    /// start.
    pub(crate) fn live_link(&self, id: &str, owner: &str, live: &Live) -> Arc<LiveLink> {
        let mut lives = self.lives.lock().unwrap();
        lives.entry(id.to_string()).or_insert_with(|| Arc::new(LiveLink::new(owner, live))).clone()
    }

    /// A message from `who` to their live job, queued or running.
    pub fn live_input(&self, who: &Identity, id: &str, message: LiveMessage) -> Result<(), ServiceError> {
        let link = self.lives.lock().unwrap().get(id).cloned();
        let running = || self.store.state(id).ok().flatten().is_some_and(|s| !s.is_terminal());
        match link {
            Some(link) if who.may_see(&link.owner) && running() => {
                link.push(message, who.user == link.owner);
                Ok(())
            }
            Some(link) if !who.may_see(&link.owner) => Err(ServiceError::NotFound(id.into())),
            _ => {
                self.status(who, id)?;
                Err(ServiceError::NotLive(id.into()))
            }
        }
    }

    /// Jobs (as [`Store::list`]) with places and counters filled in: a user's own, or for an admin
    /// everyone's (or `owner`'s).
    pub fn list(
        &self,
        who: &Identity,
        owner: Option<&str>,
        state: Option<JobState>,
    ) -> Result<Vec<JobStatus>, ServiceError> {
        let owner = if who.is_admin() { owner } else { Some(who.user.as_str()) };
        let mut list = self.store.list(None, owner, state)?;
        self.annotate(&mut list)?;
        Ok(list)
    }

    /// Stored batches of a job `who` may see, from `from_seq`.
    pub fn batches(
        &self,
        who: &Identity,
        id: &str,
        from_seq: u64,
        mut each: impl FnMut(&SpikeBatch),
    ) -> Result<(), ServiceError> {
        self.status(who, id)?;
        // A page at a time: a reader holds a page, never the run.
        let mut next = from_seq;
        loop {
            let page = self.store.batches_page(id, next, 64, 1 << 20)?;
            let Some(last) = page.last() else { return Ok(()) };
            next = last.seq + 1;
            page.iter().for_each(&mut each);
        }
    }

    /// Pin (or unpin) a job of `who`: a pinned job outlives the retention.
    pub fn pin(&self, who: &Identity, id: &str, pinned: bool) -> Result<JobStatus, ServiceError> {
        self.status(who, id)?;
        self.store.pin(id, pinned)?;
        self.status(who, id)
    }

    /// Delete what the retention no longer keeps: ended, unpinned jobs older than the retention,
    /// and each owner's oldest beyond their store quota. A few at a time, each in its own small
    /// transactions, so that running jobs never wait long on the store. Returns how many went.
    pub fn compact(&self) -> Result<usize, StoreError> {
        const AT_ONCE: usize = 64;
        let cutoff = self.retention.map_or(0, |keep| now_ms().saturating_sub(keep.as_millis() as u64));
        let max_bytes = |owner: &str| {
            let who = self.auth.identity_of(owner).unwrap_or_else(|| Identity::user(owner));
            self.auth.quotas(&who, &self.quotas).max_store_bytes_per_user.unwrap_or(u64::MAX)
        };
        let mut deleted = 0;
        loop {
            let doomed = self.store.expired(cutoff, max_bytes, AT_ONCE)?;
            for id in &doomed {
                self.store.delete(id)?;
            }
            deleted += doomed.len();
            if doomed.len() < AT_ONCE {
                return Ok(deleted);
            }
        }
    }

    /// A completed job's result.
    pub fn result(&self, who: &Identity, id: &str) -> Result<s2_proto::RunResult, ServiceError> {
        let status = self.status(who, id)?;
        self.store.result(id)?.ok_or_else(|| ServiceError::NotCompleted { id: id.into(), state: status.state })
    }

    /// The stored bytes of the record of a completed job's result `who` may see (its voltages
    /// and summary; the batches are apart): what reading it will cost.
    pub fn result_record_bytes(&self, who: &Identity, id: &str) -> Result<u64, ServiceError> {
        let status = self.status(who, id)?;
        self.store
            .result_record_bytes(id)?
            .ok_or_else(|| ServiceError::NotCompleted { id: id.into(), state: status.state })
    }

    /// Job `id`'s spec, for its owner or an admin.
    pub fn spec(&self, who: &Identity, id: &str) -> Result<Job, ServiceError> {
        self.status(who, id)?;
        self.store.spec(id)?.ok_or_else(|| ServiceError::NotFound(id.into()))
    }

    /// Whether some runner takes `target`.
    pub fn serves(&self, target: Target) -> bool {
        self.routing.serves(target)
    }

    /// Whether a service of the lab heard from lately takes `target` (this one, or another
    /// sharing its store).
    fn lab_serves(&self, target: Target) -> Result<bool, StoreError> {
        let takes = |m: &s2_proto::service::LabMember| match target {
            Target::OnBoard(name) => m.name == name.as_str() && m.serves.contains(&Target::Board),
            target => m.serves.contains(&target),
        };
        Ok(self.store.members()?.iter().any(|m| m.state != s2_proto::service::MemberState::Silent && takes(m)))
    }

    pub(crate) fn wake_workers(&self) {
        let (lock, condvar) = &self.work;
        *lock.lock().unwrap() += 1;
        condvar.notify_all();
    }

    /// A job's state changed: tell its followers and the publisher its status.
    pub(crate) fn job_changed(&self, id: &str) {
        // A status costs store reads (and, while queued, the scheduler's order): only for listeners.
        if !self.events.heard(id) {
            return;
        }
        match self.status_of(id) {
            Ok(Some(status)) => {
                let owner = status.owner.clone();
                let encoding = status.publication_encoding;
                self.events.publish(JobRef { owner: &owner, id, encoding }, JobEvent::Status(Arc::new(status)));
            }
            Ok(None) => {}
            Err(error) => tracing::error!(%error, "reading a status to publish"),
        }
    }

    /// Carry out an admin action (admins only) and return the resulting state.
    pub fn admin(&self, who: &Identity, action: AdminAction) -> Result<AdminState, ServiceError> {
        if !who.is_admin() {
            return Err(ServiceError::Forbidden(format!("admin action {}", action.name())));
        }
        match action {
            AdminAction::State => {}
            AdminAction::Pause => {
                // No worker is between its pause check and its claim once this is set.
                let _closed = self.claim_gate.write().unwrap_or_else(std::sync::PoisonError::into_inner);
                self.paused.store(true, Ordering::SeqCst);
            }
            AdminAction::Resume => {
                self.paused.store(false, Ordering::SeqCst);
                self.draining.store(false, Ordering::SeqCst);
            }
            AdminAction::Drain => self.draining.store(true, Ordering::SeqCst),
            AdminAction::Quarantine => self.routing.quarantine(&who.user),
            AdminAction::Release => self.routing.release(),
        }
        // The state the action made, before the workers it wakes change it again.
        let state = self.admin_state();
        if action != AdminAction::State {
            tracing::warn!(by = %who.user, action = action.name(), "admin action");
            self.wake_workers();
        }
        Ok(state)
    }

    /// Whether the queue runs and takes submissions, and the board's health.
    pub fn admin_state(&self) -> AdminState {
        let health = self.routing.health();
        AdminState {
            paused: self.paused.load(Ordering::SeqCst),
            draining: self.draining.load(Ordering::SeqCst),
            quarantined: health.quarantine_reason.is_some(),
            consecutive_faults: health.consecutive_faults,
            quarantine_after: health.quarantine_after,
            quarantine_reason: health.quarantine_reason,
        }
    }
}

/// A random 16-bit number: where a service's job counter starts.
fn random_u16() -> u16 {
    let mut bytes = [0u8; 2];
    getrandom::getrandom(&mut bytes).expect("the operating system's random generator");
    u16::from_le_bytes(bytes)
}

/// The wait before the job `ahead` places from the front of a queue starts: the rest of the
/// running job and `ahead` mean run times (`None` without recent run times).
fn eta(mean_ms: Option<u64>, running_for_ms: Option<u64>, ahead: usize) -> Option<u64> {
    mean_ms.map(|m| m * ahead as u64 + running_for_ms.map_or(0, |r| m.saturating_sub(r)))
}
