//! The job service: accepts jobs into the durable store, runs them on worker threads, one board
//! run at a time in the order of its [`Scheduler`], streams batches into the store as they come.
//! Every request names who asks ([`Identity`]): users reach only their own jobs, admins all
//! jobs and the admin actions (pause, drain, board quarantine).

use crate::auth::{Auth, Identity};
use crate::live::LiveLink;
use crate::metrics::Metrics;
use crate::runner::{Progress, RunError, Runner, MAX_ATTEMPTS};
use crate::store::{Claimed, Queued, Store, StoreError};
use s2_proto::live::{Live, LiveMessage, PolarState};
use s2_proto::service::{AdminState, ApiError, JobState, JobStatus, Submission, Target};
use s2_proto::{validate, Job, Limits, SpecErrors, SpikeBatch};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// How often a running live job publishes its status with the counters.
const LIVE_STATUS_EVERY: Duration = Duration::from_secs(1);

/// Per-owner limits of a shared service; `None` is unlimited.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Quotas {
    pub max_queued_per_user: Option<u32>,
    pub max_steps_per_job: Option<u32>,
    /// Board time per owner over the last 24 hours.
    pub board_seconds_per_day: Option<u64>,
}

/// Why a request of the service API was refused. [`ServiceError::api`] gives its wire form,
/// the same over HTTP and zenoh.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("invalid job:\n{0}")]
    Invalid(SpecErrors),
    #[error("{quota} exceeded: {message}")]
    Quota { quota: &'static str, message: String },
    #[error("this service does not run {0} jobs")]
    WrongTarget(&'static str),
    #[error("the service is draining: it takes no new jobs until an admin resumes it")]
    Draining,
    /// Also the answer for another user's job, so that job ids do not leak.
    #[error("no job {0}")]
    NotFound(String),
    #[error("job {id} has already ended ({state})")]
    Ended { id: String, state: &'static str },
    #[error("job {id} is {state}; its result exists once it has completed")]
    NotCompleted { id: String, state: &'static str },
    #[error("{0} needs the admin role")]
    Forbidden(String),
    #[error("job {0} is not a live job that is queued or running")]
    NotLive(String),
    #[error("invalid live settings: {0}")]
    InvalidLive(String),
    #[error("live jobs do not run on target {0} here: submit them with target sim or any")]
    LiveUnsupported(&'static str),
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl ServiceError {
    /// The error as the APIs send it: a code, the message, and the field it concerns.
    pub fn api(&self) -> ApiError {
        let (code, field) = match self {
            ServiceError::Invalid(errors) => ("invalid_job", errors.0.first().map(|e| format!("job.{}", e.path))),
            ServiceError::Quota { quota, .. } => ("quota_exceeded", Some(quota.to_string())),
            ServiceError::WrongTarget(_) => ("wrong_target", Some("target".into())),
            ServiceError::Draining => ("draining", None),
            ServiceError::NotFound(_) => ("not_found", None),
            ServiceError::Ended { .. } => ("already_ended", None),
            ServiceError::NotCompleted { .. } => ("not_completed", None),
            ServiceError::Forbidden(_) => ("forbidden", None),
            ServiceError::NotLive(_) => ("not_live", None),
            ServiceError::InvalidLive(_) => ("invalid_job", Some("live".into())),
            ServiceError::LiveUnsupported(_) => ("wrong_target", Some("target".into())),
            ServiceError::Store(_) => ("internal", None),
        };
        let message = match self {
            ServiceError::Quota { message, .. } => message.clone(),
            other => other.to_string(),
        };
        ApiError { code: code.into(), message, field }
    }
}

/// What an admin can do to a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdminAction {
    /// Just look.
    State,
    /// Workers take no new jobs.
    Pause,
    /// Undo pause and drain.
    Resume,
    /// Refuse new submissions; what is queued still runs.
    Drain,
    /// Take the board out of service by hand.
    Quarantine,
    /// Put a quarantined board back in service.
    Release,
}

impl AdminAction {
    pub const ALL: [AdminAction; 6] = [
        AdminAction::State,
        AdminAction::Pause,
        AdminAction::Resume,
        AdminAction::Drain,
        AdminAction::Quarantine,
        AdminAction::Release,
    ];

    pub fn name(self) -> &'static str {
        match self {
            AdminAction::State => "state",
            AdminAction::Pause => "pause",
            AdminAction::Resume => "resume",
            AdminAction::Drain => "drain",
            AdminAction::Quarantine => "quarantine",
            AdminAction::Release => "release",
        }
    }

    pub fn parse(text: &str) -> Option<AdminAction> {
        AdminAction::ALL.into_iter().find(|a| a.name() == text)
    }
}

/// How a service is set up beyond its runners.
pub struct Settings {
    pub scheduler: Box<dyn Scheduler>,
    /// The service's quotas, under the tokens file's group and user quotas.
    pub quotas: Quotas,
    pub auth: Auth,
    /// Board faults in a row that quarantine the board.
    pub quarantine_after: u32,
    /// Longest wall time of a live job.
    pub max_live: Option<Duration>,
}

impl Default for Settings {
    /// FIFO, no quotas, one random admin token (see [`Auth::local_token`]), quarantine after 3.
    fn default() -> Self {
        Settings {
            scheduler: Box::new(Fifo),
            quotas: Quotas::default(),
            auth: Auth::single(crate::auth::new_token(), Identity::admin("local")),
            quarantine_after: 3,
            max_live: None,
        }
    }
}

#[derive(Debug, Default)]
struct Health {
    consecutive_faults: u32,
    quarantine_reason: Option<String>,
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
    Polar(&'a str, &'a PolarState),
}

/// Observes events; returns whether it could pass the event on.
type Tap = Box<dyn Fn(Event) -> bool + Send + Sync>;

pub struct Service {
    pub name: String,
    pub store: Store,
    pub auth: Auth,
    runners: Vec<(Arc<dyn Runner>, Vec<Target>)>,
    scheduler: Box<dyn Scheduler>,
    quotas: Quotas,
    limits: Limits,
    cancels: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Wakes idle workers on a new job or an admin action.
    work: (Mutex<u64>, Condvar),
    /// Bumped whenever a batch or a state is stored; streams wait on it.
    pub changes: tokio::sync::watch::Sender<u64>,
    next_id: AtomicU64,
    shutdown: AtomicBool,
    paused: AtomicBool,
    draining: AtomicBool,
    health: Mutex<Health>,
    quarantine_after: u32,
    max_live: Option<Duration>,
    /// Live jobs run since the service started (their counters outlive the run).
    lives: Mutex<HashMap<String, Arc<LiveLink>>>,
    /// Jobs whose owner's lease token is present — also before the job starts running.
    lease_tokens: Mutex<std::collections::HashSet<String>>,
    pub metrics: Metrics,
    tap: std::sync::OnceLock<Tap>,
}

impl Service {
    /// `runners` pairs each runner with the submission targets it takes.
    pub fn new(name: &str, store: Store, runners: Vec<(Arc<dyn Runner>, Vec<Target>)>) -> Arc<Service> {
        Service::with(name, store, runners, Settings::default())
    }

    pub fn with(
        name: &str,
        store: Store,
        runners: Vec<(Arc<dyn Runner>, Vec<Target>)>,
        settings: Settings,
    ) -> Arc<Service> {
        Arc::new(Service {
            name: name.into(),
            store,
            auth: settings.auth,
            runners,
            scheduler: settings.scheduler,
            quotas: settings.quotas,
            limits: Limits::default(),
            cancels: Mutex::new(HashMap::new()),
            work: (Mutex::new(0), Condvar::new()),
            changes: tokio::sync::watch::channel(0).0,
            next_id: AtomicU64::new(0),
            shutdown: AtomicBool::new(false),
            paused: AtomicBool::new(false),
            draining: AtomicBool::new(false),
            health: Mutex::new(Health::default()),
            quarantine_after: settings.quarantine_after.max(1),
            max_live: settings.max_live,
            lives: Mutex::new(HashMap::new()),
            lease_tokens: Mutex::new(std::collections::HashSet::new()),
            metrics: Metrics::default(),
            tap: std::sync::OnceLock::new(),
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

    fn status_of(&self, id: &str) -> Result<Option<JobStatus>, StoreError> {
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

    /// Live job `id`'s link: made at submission (or when the service starts, for a job queued
    /// before a restart), so that inputs sent while the job waits in the queue are kept for its
    /// start.
    fn live_link(&self, id: &str, owner: &str, live: &Live) -> Arc<LiveLink> {
        let mut lives = self.lives.lock().unwrap();
        lives.entry(id.to_string()).or_insert_with(|| Arc::new(LiveLink::new(owner, live))).clone()
    }

    /// A message from `who` to their live job, queued or running.
    pub fn live_input(&self, who: &Identity, id: &str, message: LiveMessage) -> Result<(), ServiceError> {
        let link = self.lives.lock().unwrap().get(id).cloned();
        let running = || self.store.state(id).ok().flatten().is_some_and(|s| !s.is_terminal());
        match link {
            Some(link) if who.may_see(&link.owner) && running() => {
                link.push(message);
                Ok(())
            }
            Some(link) if !who.may_see(&link.owner) => Err(ServiceError::NotFound(id.into())),
            _ => {
                self.status(who, id)?;
                Err(ServiceError::NotLive(id.into()))
            }
        }
    }

    /// The lease token of live job `id` appeared or went away.
    pub fn lease_token(&self, id: &str, present: bool) {
        let mut tokens = self.lease_tokens.lock().unwrap();
        if present {
            tokens.insert(id.to_string());
        } else {
            tokens.remove(id);
        }
        if let Some(link) = self.lives.lock().unwrap().get(id) {
            link.token(present);
        }
    }

    /// Jobs (as [`Store::list`]) with places and counters filled in: a user's own, or for an admin
    /// everyone's (or `owner`'s).
    pub fn list(
        &self,
        who: &Identity,
        owner: Option<&str>,
        state: Option<JobState>,
    ) -> Result<Vec<JobStatus>, StoreError> {
        let owner = if who.is_admin() { owner } else { Some(who.user.as_str()) };
        let mut list = self.store.list(None, owner, state)?;
        self.annotate(&mut list)?;
        Ok(list)
    }

    /// Stored batches of a job `who` may see, from `from_seq`.
    pub fn batches(&self, who: &Identity, id: &str, from_seq: u64) -> Result<Vec<SpikeBatch>, ServiceError> {
        self.status(who, id)?;
        Ok(self.store.batches_from(id, from_seq)?)
    }

    /// A completed job's result.
    pub fn result(&self, who: &Identity, id: &str) -> Result<s2_proto::RunResult, ServiceError> {
        let status = self.status(who, id)?;
        self.store.result(id)?.ok_or_else(|| ServiceError::NotCompleted { id: id.into(), state: status.state.name() })
    }

    fn place(&self, jobs: &mut [JobStatus]) -> Result<(), StoreError> {
        if !jobs.iter().any(|j| j.state == JobState::Queued) {
            return Ok(());
        }
        for (index, (runner, _)) in self.runners.iter().enumerate() {
            let takes = self.takes(index);
            let order = self.scheduler.order(&self.store, &takes)?;
            let (mean, running_for) = self.store.run_times(runner.target())?;
            for job in jobs.iter_mut().filter(|j| j.state == JobState::Queued && takes.contains(&j.target)) {
                if let Some(k) = order.iter().position(|q| q.id == job.id) {
                    job.queue_position = Some(k as u32 + 1);
                    job.eta_ms = mean.map(|m| m * k as u64 + running_for.map_or(0, |r| m.saturating_sub(r)));
                }
            }
        }
        Ok(())
    }

    /// The targets runner `index` takes now: a quarantined board takes none, and the CPU twin
    /// then also takes `target: any`.
    fn takes(&self, index: usize) -> Vec<Target> {
        let (runner, targets) = &self.runners[index];
        if !self.quarantined() {
            return targets.clone();
        }
        match runner.target() {
            Target::Board => Vec::new(),
            _ if self.serves(Target::Board) && !targets.contains(&Target::Any) => {
                targets.iter().copied().chain([Target::Any]).collect()
            }
            _ => targets.clone(),
        }
    }

    fn quarantined(&self) -> bool {
        self.health.lock().unwrap().quarantine_reason.is_some()
    }

    /// What each runner reports about itself (for `/v1/board`).
    pub fn runners(&self) -> Vec<serde_json::Value> {
        self.runners
            .iter()
            .enumerate()
            .map(|(index, (runner, _))| {
                serde_json::json!({
                    "runs": runner.target().name(),
                    "takes": self.takes(index).iter().map(|t| t.name()).collect::<Vec<_>>(),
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

    fn wake_workers(&self) {
        let (lock, condvar) = &self.work;
        *lock.lock().unwrap() += 1;
        condvar.notify_all();
    }

    /// Observe batches and state changes (set once).
    pub fn set_tap(&self, tap: Tap) {
        let _ = self.tap.set(tap);
    }

    /// A job's state changed: wake streams and tell the observer.
    fn job_changed(&self, id: &str) {
        self.changed();
        if let Some(tap) = self.tap.get() {
            if let Ok(Some(status)) = self.status_of(id) {
                tap(Event::State(&status));
            }
        }
    }

    /// Validate and store a job of `who` (an admin may submit for another owner); it is durable
    /// when this returns.
    pub fn submit(&self, who: &Identity, submission: &Submission) -> Result<JobStatus, ServiceError> {
        let Submission { priority, job, .. } = submission;
        let target = &self.target_of(submission)?;
        let owner = if who.is_admin() && !submission.owner.is_empty() { &submission.owner } else { &who.user };
        if !self.serves(*target) {
            return Err(ServiceError::WrongTarget(target.name()));
        }
        if self.draining.load(Ordering::SeqCst) {
            return Err(ServiceError::Draining);
        }
        validate(job, &self.limits).map_err(ServiceError::Invalid)?;
        if let Some(live) = &submission.live {
            check_live(job, live)?;
        }
        let owner_identity = Identity { user: owner.clone(), ..who.clone() };
        self.check_quotas(&self.auth.quotas(&owner_identity, &self.quotas), owner, *target, job)?;
        let id = format!("{:x}-{:04x}", crate::store::now_ms(), self.next_id.fetch_add(1, Ordering::SeqCst) & 0xFFFF);
        self.store.submit_live(&id, owner, *target, *priority, job, submission.live.as_ref())?;
        if let Some(live) = &submission.live {
            self.live_link(&id, owner, live);
        }
        self.wake_workers();
        self.job_changed(&id);
        self.status_of(&id)?.ok_or(ServiceError::NotFound(id))
    }

    /// Where a submission runs: its target, except that a live `any` job goes to a runner that
    /// runs live jobs (the CPU twin), and a live job for a runner that cannot is refused.
    fn target_of(&self, submission: &Submission) -> Result<Target, ServiceError> {
        if submission.live.is_none() {
            return Ok(submission.target);
        }
        let live_targets: Vec<Target> =
            self.runners.iter().filter(|(runner, _)| runner.runs_live()).flat_map(|(_, t)| t.clone()).collect();
        match submission.target {
            Target::Any if !live_targets.contains(&Target::Any) => live_targets
                .iter()
                .copied()
                .find(|&t| t != Target::Any)
                .ok_or(ServiceError::LiveUnsupported(Target::Any.name())),
            target if self.serves(target) && !live_targets.contains(&target) => {
                Err(ServiceError::LiveUnsupported(target.name()))
            }
            target => Ok(target),
        }
    }

    /// Refuse a submission that would break one of the owner's quotas, saying when it refills.
    fn check_quotas(&self, q: &Quotas, owner: &str, target: Target, job: &Job) -> Result<(), ServiceError> {
        if let Some(max) = q.max_steps_per_job.filter(|&max| job.run.steps > max) {
            return Err(ServiceError::Quota {
                quota: "max_steps_per_job",
                message: format!("the job has {} steps; at most {max} are allowed per job", job.run.steps),
            });
        }
        if let Some(max) = q.max_queued_per_user {
            let queued = self.store.counts(Some(owner))?.get(&JobState::Queued).copied().unwrap_or(0) as u32;
            if queued >= max {
                return Err(ServiceError::Quota {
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
                return Err(ServiceError::Quota {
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

    /// Cancel a queued or running job of `who`.
    pub fn cancel(&self, who: &Identity, id: &str) -> Result<JobStatus, ServiceError> {
        let state = self.status(who, id)?.state;
        if state.is_terminal() {
            return Err(ServiceError::Ended { id: id.into(), state: state.name() });
        }
        if state == JobState::Queued {
            self.store.transition(id, JobState::Cancelled, Some("cancelled"), Some("cancelled before it ran"))?;
        } else if let Some(flag) = self.cancels.lock().unwrap().get(id) {
            flag.store(true, Ordering::SeqCst);
        }
        self.job_changed(id);
        self.status(who, id)
    }

    /// Carry out an admin action (admins only) and return the resulting state.
    pub fn admin(&self, who: &Identity, action: AdminAction) -> Result<AdminState, ServiceError> {
        if !who.is_admin() {
            return Err(ServiceError::Forbidden(format!("admin action {}", action.name())));
        }
        match action {
            AdminAction::State => {}
            AdminAction::Pause => self.paused.store(true, Ordering::SeqCst),
            AdminAction::Resume => {
                self.paused.store(false, Ordering::SeqCst);
                self.draining.store(false, Ordering::SeqCst);
            }
            AdminAction::Drain => self.draining.store(true, Ordering::SeqCst),
            AdminAction::Quarantine => {
                self.health.lock().unwrap().quarantine_reason = Some(format!("quarantined by {}", who.user))
            }
            AdminAction::Release => *self.health.lock().unwrap() = Health::default(),
        }
        if action != AdminAction::State {
            tracing::warn!(by = %who.user, action = action.name(), "admin action");
            self.wake_workers();
        }
        Ok(self.admin_state())
    }

    pub fn admin_state(&self) -> AdminState {
        let health = self.health.lock().unwrap();
        AdminState {
            paused: self.paused.load(Ordering::SeqCst),
            draining: self.draining.load(Ordering::SeqCst),
            quarantined: health.quarantine_reason.is_some(),
            consecutive_faults: health.consecutive_faults,
            quarantine_after: self.quarantine_after,
            quarantine_reason: health.quarantine_reason.clone(),
        }
    }

    /// Store a live job's batches as they come, all that are waiting in one transaction.
    /// Also publishes the job's status with its counters each second: like the store's writes,
    /// its store read must not hold up a tick.
    fn write_batches(&self, id: &str, batches: std::sync::mpsc::Receiver<SpikeBatch>) {
        let mut told = Instant::now();
        loop {
            match batches.recv_timeout(LIVE_STATUS_EVERY) {
                Ok(first) => {
                    let group: Vec<SpikeBatch> = std::iter::once(first).chain(batches.try_iter()).collect();
                    if let Err(error) = self.store.put_batches(id, &group) {
                        tracing::error!(%error, batches = group.len(), "storing live batches");
                    }
                    self.changed();
                }
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
            }
            if told.elapsed() >= LIVE_STATUS_EVERY {
                told = Instant::now();
                self.job_changed(id);
            }
        }
    }

    /// A board run ended: count faults in a row and quarantine the board at the limit.
    fn board_outcome(&self, fault: Option<&str>) {
        let mut health = self.health.lock().unwrap();
        let Some(message) = fault else {
            health.consecutive_faults = 0;
            return;
        };
        self.metrics.board_faults.fetch_add(1, Ordering::Relaxed);
        health.consecutive_faults += 1;
        if health.consecutive_faults >= self.quarantine_after && health.quarantine_reason.is_none() {
            tracing::error!(faults = health.consecutive_faults, %message, "board quarantined");
            health.quarantine_reason =
                Some(format!("{} board faults in a row; the last: {message}", health.consecutive_faults));
        }
    }

    /// Requeue what a crash interrupted, then start one worker thread per runner.
    pub fn start(self: &Arc<Self>) -> Result<Vec<String>, StoreError> {
        let requeued = self.store.requeue_interrupted()?;
        // Live jobs queued before a restart take inputs again while they wait.
        for (id, owner, live) in self.store.queued_live()? {
            self.live_link(&id, &owner, &live);
        }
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
        let runner = &self.runners[index].0;
        let first = if runner.target() == Target::Board { JobState::Mapping } else { JobState::Running };
        while !self.shutdown.load(Ordering::SeqCst) {
            let takes = self.takes(index);
            let next = if self.paused.load(Ordering::SeqCst) || takes.is_empty() {
                Ok(None)
            } else {
                self.scheduler.next(&self.store, &takes, first)
            };
            match next {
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
        let first = if runner.target() == Target::Board { JobState::Mapping } else { JobState::Running };
        let link = claimed.live.as_ref().map(|live| {
            let link = self.live_link(&id, &claimed.owner, live);
            // The lease is counted from the start.
            link.token(self.lease_tokens.lock().unwrap().contains(&id));
            link
        });
        let mut progress = Report {
            service: self,
            id: &id,
            cancel: &flag,
            phase: first,
            since: Instant::now(),
            link: link.as_deref(),
            writer: None,
        };
        let (outcome, ended) = match (&claimed.live, &link) {
            (Some(live), Some(link)) if !link.await_owner() => {
                let message = format!("its owner was not there within the lease ({} ms) to start it", live.lease_ms);
                (Err(RunError { reason: "lease_expired", message, retryable: false }), None)
            }
            // A live job's batches go out at once and reach the disk from another thread, in
            // groups, so that disk syncs never hold up a tick; all are stored before it ends.
            (Some(live), Some(link)) => std::thread::scope(|scope| {
                let (writer, batches) = std::sync::mpsc::channel();
                scope.spawn(|| self.write_batches(&id, batches));
                progress.writer = Some(writer);
                let outcome = runner.run_live(&claimed.job, live, link, self.max_live, &mut progress);
                progress.writer = None;
                match outcome {
                    Ok((result, ended)) => (Ok(result), ended),
                    Err(e) => (Err(e), None),
                }
            }),
            _ => (runner.run(&claimed.job, &mut progress), None),
        };
        progress.end();
        self.cancels.lock().unwrap().remove(&id);
        if runner.target() == Target::Board {
            match &outcome {
                Ok(_) => self.board_outcome(None),
                Err(RunError { reason: "board_fault", message, .. }) => self.board_outcome(Some(message)),
                Err(_) => {}
            }
        }
        let stored = match outcome {
            Ok(result) => self.store.complete(&id, &result).and_then(|hash| {
                tracing::info!(%hash, "completed");
                match &ended {
                    Some((reason, message)) => self.store.set_reason(&id, reason, message),
                    None => Ok(()),
                }
            }),
            Err(RunError { reason: reason @ ("cancelled" | "lease_expired"), message, .. }) => {
                self.store.transition(&id, JobState::Cancelled, Some(reason), Some(&message))
            }
            Err(RunError { retryable: true, message, reason }) if claimed.attempts < MAX_ATTEMPTS => {
                tracing::warn!(reason, %message, "attempt failed; requeued");
                self.wake_workers();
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

/// Refuse live settings the job cannot honour, naming the field.
fn check_live(job: &Job, live: &Live) -> Result<(), ServiceError> {
    if live.tick_us == Some(0) {
        return Err(ServiceError::InvalidLive("live.tick_us: must be at least 1 µs (leave it out to run free)".into()));
    }
    if let Some(spec) = &live.seqgen {
        use s2_engine::seqgen::names;
        for name in [names::WTA, names::READOUT, names::ASCENDING_DRIVE, names::DESCENDING_DRIVE, names::READOUT_DRIVE]
        {
            match job.network.populations.iter().find(|p| p.name == name) {
                Some(p) if p.size == spec.nodes => {}
                Some(p) => {
                    return Err(ServiceError::InvalidLive(format!(
                        "live.seqgen.nodes: {} nodes, but population {name:?} has {} neurons",
                        spec.nodes, p.size
                    )))
                }
                None => {
                    return Err(ServiceError::InvalidLive(format!(
                        "live.seqgen: the job has no population {name:?}: is it a designed sequence generator?"
                    )))
                }
            }
        }
    }
    Ok(())
}

struct Report<'a> {
    service: &'a Service,
    id: &'a str,
    cancel: &'a AtomicBool,
    /// A live job's link, whose counters count dropped outputs.
    link: Option<&'a LiveLink>,
    /// A live job's batch writer (see [`Service::write_batches`]).
    writer: Option<std::sync::mpsc::Sender<SpikeBatch>>,
    /// The phase the job is in and since when (for the per-phase histograms).
    phase: JobState,
    since: Instant,
}

impl Report<'_> {
    fn output_dropped(&self) {
        if let Some(link) = self.link {
            link.count(|c| c.outputs_dropped += 1);
        }
    }

    /// The current phase ended.
    fn end(&mut self) {
        self.service.metrics.observe_phase(self.phase, self.since.elapsed());
        self.since = Instant::now();
    }
}

impl Progress for Report<'_> {
    fn phase(&mut self, state: JobState) {
        // The claim already recorded the first phase.
        if state == self.phase {
            return;
        }
        self.end();
        self.phase = state;
        tracing::info!(phase = state.name(), "phase");
        if let Err(error) = self.service.store.transition(self.id, state, None, None) {
            tracing::error!(%error, "recording a phase");
        }
        self.service.job_changed(self.id);
    }

    fn batch(&mut self, batch: &SpikeBatch) {
        let tap = self.service.tap.get();
        if let Some(writer) = &self.writer {
            if tap.is_some_and(|tap| !tap(Event::Batch(self.id, batch))) {
                self.output_dropped();
            }
            if writer.send(batch.clone()).is_err() {
                tracing::error!("the live batch writer stopped");
            }
            return;
        }
        if let Err(error) = self.service.store.put_batch(self.id, batch) {
            tracing::error!(%error, "storing a batch");
        }
        self.service.changed();
        if tap.is_some_and(|tap| !tap(Event::Batch(self.id, batch))) {
            self.output_dropped();
        }
    }

    fn polar(&mut self, state: &PolarState) {
        if let Some(tap) = self.service.tap.get() {
            if !tap(Event::Polar(self.id, state)) {
                self.output_dropped();
            }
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

    fn job() -> Job {
        codec::job_from_json(include_str!("../../../examples/self_exciting.json")).unwrap()
    }

    fn submission(target: Target, job: Job) -> Submission {
        Submission { target, owner: String::new(), priority: 0, job, live: None }
    }

    fn sim_service(quotas: Quotas) -> Arc<Service> {
        let store = Store::open(std::path::Path::new(":memory:")).unwrap();
        let runner: Arc<dyn Runner> = Arc::new(SimRunner);
        Service::with("test", store, vec![(runner, vec![Target::Sim])], Settings { quotas, ..Settings::default() })
    }

    #[test]
    fn quotas_refuse_with_the_quota_named() {
        let quotas = Quotas { max_queued_per_user: Some(2), max_steps_per_job: Some(100), board_seconds_per_day: None };
        // Not started: submitted jobs stay queued.
        let service = sim_service(quotas);
        let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
        let first = service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        let error = service.submit(&ada, &submission(Target::Sim, job())).unwrap_err();
        assert!(matches!(error, ServiceError::Quota { quota: "max_queued_per_user", .. }), "{error}");
        assert_eq!(error.api().field.as_deref(), Some("max_queued_per_user"));
        // The quota refills as queued jobs leave the queue.
        service.cancel(&ada, &first.id).unwrap();
        service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        service.submit(&bob, &submission(Target::Sim, job())).unwrap();
        let mut long = job();
        long.run.steps = 101;
        let error = service.submit(&bob, &submission(Target::Sim, long)).unwrap_err().to_string();
        assert!(error.starts_with("max_steps_per_job exceeded: the job has 101 steps"), "{error}");
    }

    #[test]
    fn users_reach_only_their_own_jobs_and_admins_all() {
        let service = sim_service(Quotas::default());
        let (ada, bob, root) = (Identity::user("ada"), Identity::user("bob"), Identity::admin("root"));
        let mut claimed = submission(Target::Sim, job());
        claimed.owner = "bob".into();
        // A user cannot submit in someone else's name; an admin can.
        let id = service.submit(&ada, &claimed).unwrap().id;
        assert_eq!(service.status(&ada, &id).unwrap().owner, "ada");
        assert_eq!(service.submit(&root, &claimed).unwrap().owner, "bob");
        for refused in [
            service.status(&bob, &id).unwrap_err(),
            service.cancel(&bob, &id).unwrap_err(),
            service.batches(&bob, &id, 0).unwrap_err(),
            service.result(&bob, &id).unwrap_err(),
        ] {
            assert_eq!(refused.api().code, "not_found", "{refused}");
            assert_eq!(refused.to_string(), format!("no job {id}"));
        }
        assert_eq!(
            service.list(&bob, Some("ada"), None).unwrap().iter().map(|j| &j.owner).collect::<Vec<_>>(),
            ["bob"]
        );
        assert_eq!(service.list(&root, None, None).unwrap().len(), 2);
        assert_eq!(service.list(&root, Some("ada"), None).unwrap().len(), 1);
        assert_eq!(service.cancel(&root, &id).unwrap().state, JobState::Cancelled);
        let error = service.admin(&ada, AdminAction::Pause).unwrap_err();
        assert_eq!(
            (error.api().code.as_str(), error.to_string().as_str()),
            ("forbidden", "admin action pause needs the admin role")
        );
    }

    #[test]
    fn drain_refuses_submissions_and_pause_holds_the_queue() {
        let service = sim_service(Quotas::default());
        let (ada, root) = (Identity::user("ada"), Identity::admin("root"));
        service.start().unwrap();
        assert!(service.admin(&root, AdminAction::Pause).unwrap().paused);
        let id = service.submit(&ada, &submission(Target::Sim, job())).unwrap().id;
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(service.status(&ada, &id).unwrap().state, JobState::Queued);
        assert!(service.admin(&root, AdminAction::Drain).unwrap().draining);
        assert_eq!(service.submit(&ada, &submission(Target::Sim, job())).unwrap_err().api().code, "draining");
        let state = service.admin(&root, AdminAction::Resume).unwrap();
        assert!(!state.paused && !state.draining);
        let deadline = Instant::now() + Duration::from_secs(10);
        while service.status(&ada, &id).unwrap().state != JobState::Completed {
            assert!(Instant::now() < deadline, "the resumed queue did not run the job");
            std::thread::sleep(Duration::from_millis(20));
        }
        service.stop();
    }

    /// A board whose every run faults.
    struct FaultyBoard;

    impl Runner for FaultyBoard {
        fn target(&self) -> Target {
            Target::Board
        }
        fn run(&self, _: &Job, _: &mut dyn Progress) -> Result<s2_proto::RunResult, RunError> {
            Err(RunError { reason: "board_fault", message: "no answer from the board".into(), retryable: true })
        }
    }

    /// A service with a board that never answers (board and any jobs) and the CPU twin (sim).
    fn faulty_board_and_sim(settings: Settings) -> Arc<Service> {
        let store = Store::open(std::path::Path::new(":memory:")).unwrap();
        let board: Arc<dyn Runner> = Arc::new(FaultyBoard);
        let sim: Arc<dyn Runner> = Arc::new(SimRunner);
        let runners = vec![(board, vec![Target::Board, Target::Any]), (sim, vec![Target::Sim])];
        Service::with("test", store, runners, settings)
    }

    #[test]
    fn faults_in_a_row_quarantine_the_board_and_any_jobs_go_to_the_cpu_twin() {
        let service = faulty_board_and_sim(Settings { quarantine_after: 2, ..Settings::default() });
        let (ada, root) = (Identity::user("ada"), Identity::admin("root"));
        service.start().unwrap();
        let any = service.submit(&ada, &submission(Target::Any, job())).unwrap().id;
        let deadline = Instant::now() + Duration::from_secs(10);
        let done = loop {
            let status = service.status(&ada, &any).unwrap();
            if status.state.is_terminal() {
                break status;
            }
            assert!(Instant::now() < deadline, "the job did not end: {status:?}");
            std::thread::sleep(Duration::from_millis(20));
        };
        // Two faulty board attempts, then the CPU twin ran it.
        assert_eq!((done.state, done.runs_on, done.attempts), (JobState::Completed, Some(Target::Sim), 3), "{done:?}");
        let state = service.admin(&root, AdminAction::State).unwrap();
        assert!(state.quarantined && state.consecutive_faults == 2, "{state:?}");
        assert!(state.quarantine_reason.unwrap().contains("no answer from the board"));
        // A job for the board itself waits for the release.
        let board_job = service.submit(&ada, &submission(Target::Board, job())).unwrap().id;
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(service.status(&ada, &board_job).unwrap().state, JobState::Queued);
        assert_eq!(service.runners()[0]["takes"], serde_json::json!([]));
        assert!(!service.admin(&root, AdminAction::Release).unwrap().quarantined);
        assert_eq!(service.runners()[0]["takes"], serde_json::json!(["board", "any"]));
        service.stop();
    }

    #[test]
    fn a_live_job_queued_before_a_restart_takes_inputs_while_it_waits() {
        let path = std::env::temp_dir().join(format!("s2-restart-live-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let (ada, root) = (Identity::user("ada"), Identity::admin("root"));
        let runners = || -> Vec<(Arc<dyn Runner>, Vec<Target>)> { vec![(Arc::new(SimRunner), vec![Target::Sim])] };
        let live = Submission { live: Some(Live::default()), ..submission(Target::Sim, job()) };
        let id = {
            let before = Service::new("test", Store::open(&path).unwrap(), runners());
            before.submit(&ada, &live).unwrap().id
        };
        let after = Service::new("test", Store::open(&path).unwrap(), runners());
        after.admin(&root, AdminAction::Pause).unwrap();
        after.start().unwrap();
        let message = LiveMessage { seq: 0, step: None, input: s2_proto::live::LiveInput::KeepAlive };
        after.live_input(&ada, &id, message).unwrap();
        after.stop();
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn live_jobs_go_to_the_runner_that_runs_them() {
        let service = faulty_board_and_sim(Settings::default());
        let ada = Identity::user("ada");
        let live = |target| Submission { live: Some(Live::default()), ..submission(target, job()) };
        assert_eq!(service.submit(&ada, &live(Target::Any)).unwrap().target, Target::Sim);
        assert_eq!(service.submit(&ada, &live(Target::Sim)).unwrap().target, Target::Sim);
        let error = service.submit(&ada, &live(Target::Board)).unwrap_err().api();
        assert_eq!((error.code.as_str(), error.field.as_deref()), ("wrong_target", Some("target")));
        assert!(error.message.contains("target sim or any"), "{}", error.message);
        // Batch jobs are untouched.
        assert_eq!(service.submit(&ada, &submission(Target::Any, job())).unwrap().target, Target::Any);
    }
}
